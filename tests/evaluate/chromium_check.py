"""Open an HTML report in headless Chromium: image state, console errors, a screenshot.

No Python dependency beyond the standard library: a copy of the page gets a small script that
records, once the page has loaded, every <img>'s naturalWidth and every console error, uncaught
exception and failed resource into a <pre id="promod-check"> element; Chromium's --dump-dom
prints the DOM after the load, and the test reads the JSON back out of it. Chromium's own
console log (--enable-logging=stderr) is scanned as well, for errors the page logged before the
script ran. A second run takes a screenshot of the original page.
"""

from __future__ import annotations

import html
import json
import re
import shutil
import subprocess
import tempfile
from pathlib import Path

import numpy as np

FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--disable-dev-shm-usage",
    "--hide-scrollbars",
    "--mute-audio",
]
TIMEOUT_S = 120

_PROBE = """
<script>
(function () {
  var errors = [];
  var orig = console.error;
  console.error = function () { errors.push('console.error: ' + Array.prototype.join.call(arguments, ' '));
                                return orig.apply(console, arguments); };
  window.addEventListener('error', function (e) {
    var t = e.target;
    if (t && t !== window && (t.src || t.href)) { errors.push('failed resource: ' + (t.src || t.href).slice(0, 80)); }
    else { errors.push('uncaught: ' + e.message); }
  }, true);
  window.addEventListener('unhandledrejection', function (e) { errors.push('unhandled rejection: ' + e.reason); });
  window.addEventListener('load', function () {
    var imgs = Array.prototype.map.call(document.images, function (im) {
      return {alt: im.alt, complete: im.complete, naturalWidth: im.naturalWidth, naturalHeight: im.naturalHeight};
    });
    var pre = document.createElement('pre');
    pre.id = 'promod-check';
    pre.textContent = JSON.stringify({images: imgs, errors: errors, title: document.title,
                                      figcaptions: document.querySelectorAll('figcaption').length});
    document.body.appendChild(pre);
  });
})();
</script>
"""


def chromium() -> str | None:
    """The Chromium executable, or None where it is not installed."""
    for name in ("chromium", "chromium-browser", "google-chrome", "chrome"):
        path = shutil.which(name)
        if path:
            return path
    return None


def _run(exe: str, args: list[str], profile: Path) -> subprocess.CompletedProcess:
    return subprocess.run(
        [exe, *FLAGS, f"--user-data-dir={profile}", *args],
        capture_output=True,
        text=True,
        timeout=TIMEOUT_S,
        check=False,
    )


def check_page(report: Path, exe: str) -> dict:
    """Load `report` in headless Chromium.

    Returns
    -------
    dict
        {images: [{alt, complete, naturalWidth, naturalHeight}], errors: [str] (the page's
        console errors, uncaught exceptions, failed resources and Chromium's console log
        errors), figcaptions: int, screenshot: ndarray (H, W, 3 or 4) of the page's top}.
    """
    report = Path(report).resolve()
    with tempfile.TemporaryDirectory(prefix="promod-browser-") as tmp:
        tmp = Path(tmp)
        text = report.read_text(encoding="utf-8")
        head = re.search(r"<head[^>]*>", text)
        if head is None:
            raise AssertionError(f"{report}: no <head>")
        probed = tmp / "probed.html"
        probed.write_text(text[: head.end()] + _PROBE + text[head.end() :], encoding="utf-8")
        res = _run(
            exe,
            ["--enable-logging=stderr", "--v=0", "--virtual-time-budget=10000", "--dump-dom", probed.as_uri()],
            tmp / "profile-dom",
        )
        found = re.search(r"<pre id=\"promod-check\">(.*?)</pre>", res.stdout, re.S)
        if found is None:
            raise AssertionError(f"chromium printed no check result (exit {res.returncode}): {res.stderr[-2000:]}")
        out = json.loads(html.unescape(found.group(1)))
        # Chromium's console log: CONSOLE lines that the page logged at error level
        for line in res.stderr.splitlines():
            if "CONSOLE" in line and ("ERROR" in line.split("CONSOLE")[0] or "Uncaught" in line):
                out["errors"].append("chromium log: " + line.strip()[:300])
        shot = tmp / "shot.png"
        res = _run(exe, ["--window-size=1200,1600", f"--screenshot={shot}", report.as_uri()], tmp / "profile-shot")
        if not shot.is_file():
            raise AssertionError(f"chromium wrote no screenshot (exit {res.returncode}): {res.stderr[-2000:]}")
        from matplotlib.image import imread

        out["screenshot"] = np.asarray(imread(shot))
    return out


def assert_page_ok(report: Path, exe: str, *, min_images: int = 1) -> dict:
    """Every image loads, no console error, the screenshot is not blank; returns check_page's."""
    res = check_page(report, exe)
    imgs = res["images"]
    assert len(imgs) >= min_images, f"{len(imgs)} images, expected at least {min_images}"
    broken = [im["alt"] for im in imgs if not im["complete"] or im["naturalWidth"] <= 0]
    assert not broken, f"images that did not load: {broken}"
    assert res["errors"] == [], res["errors"]
    rgb = res["screenshot"][..., :3].astype(float)
    rgb = rgb / 255.0 if rgb.max() > 1.0 else rgb
    ink = np.mean(np.any(np.abs(rgb - rgb.reshape(-1, 3).mean(0)) > 0.1, axis=-1))
    assert rgb.std() > 0.02 and ink > 0.01, f"the screenshot looks blank (std {rgb.std():.4f}, ink {ink:.4f})"
    return res
