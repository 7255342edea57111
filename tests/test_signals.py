"""Atomic artifacts under SIGTERM and SIGINT: a killed command leaves the old artifact or none,
never a half one, and no temporary (``.NAME.tmp-*``) beside it.

Each test starts a real `promod` command in a subprocess, pauses it at a chosen moment of the
write (a patched step prints READY, then sleeps), sends the signal and checks the directory. The
slow set also sends signals after plain delays into full-size commands.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
# SIGINT's cleanup is older than SIGTERM's: the default run checks SIGTERM, the slow set both
SIGNALS = [pytest.param(signal.SIGTERM, id="SIGTERM"), pytest.param(signal.SIGINT, id="SIGINT", marks=pytest.mark.slow)]

# Runs promod's CLI with one function wrapped: after it returns, print READY and sleep (so the
# test signals the command at that moment of the write).
_PAUSED_CLI = r"""
import importlib, os, sys, time
module, name, only = sys.argv[1], sys.argv[2], sys.argv[3]
mod = importlib.import_module(module)
real = getattr(mod, name)
def paused(*args, **kwargs):
    out = real(*args, **kwargs)
    if not only or any(only in str(a) for a in args):
        print("READY", flush=True)
        time.sleep(60)
    return out
setattr(mod, name, paused)
from promod.cli import app
sys.argv = ["promod", *sys.argv[4:]]
app()
"""


_CLI = [sys.executable, "-c", "import sys; from promod.cli import app; sys.argv[0] = 'promod'; app()"]


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT / "src"), env.get("PYTHONPATH", "")])
    env["PYTHONUNBUFFERED"] = "1"
    return env


def _signal_when_ready(cmd: list[str], sig: int, cwd: Path, *, timeout: float = 240.0) -> int:
    """Start cmd, wait for its READY line, send sig; its exit code (None if it never paused)."""
    proc = subprocess.Popen(cmd, cwd=cwd, env=_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + timeout
        for line in proc.stdout:
            if line.strip() == "READY":
                proc.send_signal(sig)
                break
            if time.monotonic() > deadline:  # pragma: no cover - a hung command
                break
        else:
            _, err = proc.communicate(timeout=30)
            pytest.fail(f"command ended (rc {proc.returncode}) before the paused step: {err[-2000:]}")
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:  # pragma: no cover
            proc.kill()
            proc.wait()
    return proc.returncode


def _paused(module: str, name: str, *args: str, only: str = "") -> list[str]:
    return [sys.executable, "-c", _PAUSED_CLI, module, name, only, *args]


def _leftovers(parent: Path, name: str) -> list[str]:
    return sorted(p.name for p in parent.iterdir() if p.name.startswith(f".{name}."))


def _snapshot(path: Path) -> dict[str, bytes]:
    if path.is_file():
        return {"": path.read_bytes()}
    return {str(p.relative_to(path)): p.read_bytes() for p in sorted(path.rglob("*")) if p.is_file()}


# ---- datasets ---------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def telemetry(tmp_path_factory):
    sys.path.insert(0, str(ROOT / "tests" / "data"))
    try:
        from data_helpers import circle_log, mapping_text, write_csv
    finally:
        sys.path.pop(0)
    d = tmp_path_factory.mktemp("telemetry")
    write_csv(circle_log(), d / "log.csv")
    (d / "map.toml").write_text(mapping_text(), encoding="utf-8")
    return d


def _import(d: Path, out: str, *extra: str) -> list[str]:
    return ["demos", "import", str(d / "log.csv"), "--mapping", str(d / "map.toml"), "--out", out, *extra]


@pytest.mark.parametrize("sig", SIGNALS)
@pytest.mark.parametrize(
    "stage", [("promod.data.store", "_write_parquet"), ("promod._io", "fsync_tree")], ids=lambda s: s[1]
)
def test_killed_dataset_write_leaves_nothing(telemetry, tmp_path, sig, stage):
    rc = _signal_when_ready(_paused(*stage, *_import(telemetry, "ds")), sig, tmp_path)
    assert rc == 130
    assert sorted(p.name for p in tmp_path.iterdir()) == []  # no dataset, no .ds.tmp-*


@pytest.mark.parametrize("sig", SIGNALS)
def test_killed_dataset_overwrite_keeps_the_old_one(telemetry, tmp_path, sig):
    old = subprocess.run([*_CLI, *_import(telemetry, "ds")], cwd=tmp_path, env=_env(), capture_output=True, text=True)
    assert old.returncode == 0, old.stderr
    before = _snapshot(tmp_path / "ds")
    cmd = _paused("promod.data.store", "_write_manifest", *_import(telemetry, "ds", "--overwrite"))
    assert _signal_when_ready(cmd, sig, tmp_path) == 130
    assert _leftovers(tmp_path, "ds") == []
    assert _snapshot(tmp_path / "ds") == before


# ---- files: driving lines, reports --------------------------------------------------------------


@pytest.mark.parametrize("sig", SIGNALS)
def test_killed_file_write_keeps_the_old_file(tmp_path, sig):
    out = tmp_path / "line.csv"
    out.write_text("old\n")
    # pause after the temporary file is complete, before its rename (os.chmod on the .tmp- file)
    cmd = _paused("os", "chmod", "line", "halvorsund", "--out", str(out), only=".line.csv.tmp-")
    assert _signal_when_ready(cmd, sig, tmp_path) == 130
    assert _leftovers(tmp_path, "line.csv") == []
    assert out.read_text() == "old\n"


# ---- the target trajectory (.npz) ----------------------------------------------------------------

_TARGET = r"""
import sys, time
import numpy as np
sys.path.insert(0, sys.argv[2])
from test_target_trajectory import make_lap
from promod._io import terminate_as_interrupt
from promod.model.target_trajectory import TargetTrajectory
from promod.track import builtin
circ = builtin("halvorsund")
g = np.random.default_rng(3)
tt = TargetTrajectory.fit([make_lap(circ, g.normal(0.0, 0.4), 0.0, lap=i, ds=1.5) for i in range(4)], circ,
                          spacing=10.0)
real = np.savez
def paused(*a, **k):
    real(*a, **k)
    print("READY", flush=True)
    time.sleep(60)
with terminate_as_interrupt():
    try:
        np.savez = paused
        tt.save(sys.argv[1])
    except KeyboardInterrupt:
        sys.exit(130)
"""


@pytest.mark.parametrize("sig", SIGNALS)
def test_killed_target_save_keeps_the_old_file(tmp_path, sig):
    out = tmp_path / "target.npz"
    out.write_bytes(b"old")
    cmd = [sys.executable, "-c", _TARGET, str(out), str(ROOT / "tests" / "model")]
    assert _signal_when_ready(cmd, sig, tmp_path) == 130
    assert _leftovers(tmp_path, "target.npz") == []
    assert out.read_bytes() == b"old"


# ---- bundles and the demo (slow: real training and simulation) ------------------------------------


@pytest.fixture(scope="module")
def demos(tmp_path_factory):
    d = tmp_path_factory.mktemp("demos")
    res = subprocess.run(
        [*_CLI, "demos", "generate", "--out", "ds", "--drivers", "smooth", "--tracks", "halvorsund", "--laps", "2"],
        cwd=d,
        env=_env(),
        capture_output=True,
        text=True,
    )
    assert res.returncode == 0, res.stderr
    return d / "ds"


@pytest.mark.slow
@pytest.mark.parametrize("sig", SIGNALS)
@pytest.mark.parametrize(
    "stage", [("promod.model.bundle", "_plot_curves"), ("promod._io", "fsync_tree")], ids=lambda s: s[1]
)
def test_killed_training_keeps_the_old_bundle(demos, tmp_path, sig, stage):
    train = ["train", "--demos", str(demos), "--driver", "smooth", "--out", "b", "--max-epochs", "1"]
    first = subprocess.run([*_CLI, *train], cwd=tmp_path, env=_env(), capture_output=True, text=True)
    assert first.returncode == 0, first.stderr
    before = _snapshot(tmp_path / "b")
    assert _signal_when_ready(_paused(*stage, *train, "--overwrite"), sig, tmp_path) == 130
    assert _leftovers(tmp_path, "b") == []
    assert _snapshot(tmp_path / "b") == before


@pytest.mark.slow
@pytest.mark.parametrize("sig", SIGNALS)
@pytest.mark.parametrize("delay", [1.0, 3.0, 6.0, 10.0])
def test_generate_killed_after_a_delay(tmp_path, sig, delay):
    """The issue's command: `timeout -s TERM 6 promod demos generate ...`, at several moments."""
    cmd = [*_CLI, "demos", "generate", "--out", "ds", "--drivers", "smooth", "--tracks", "halvorsund", "--laps", "20"]
    proc = subprocess.Popen(cmd, cwd=tmp_path, env=_env(), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    time.sleep(delay)
    proc.send_signal(sig)
    proc.communicate(timeout=120)
    assert _leftovers(tmp_path, "ds") == []
    assert not (tmp_path / "ds").exists() or (tmp_path / "ds" / "manifest.json").is_file()


@pytest.mark.slow
@pytest.mark.parametrize("sig", SIGNALS)
@pytest.mark.parametrize("delay", [4.0, 12.0, 25.0])
def test_demo_killed_after_a_delay(tmp_path, sig, delay):
    out = tmp_path / "demo_out"
    out.mkdir()
    (out / "summary.json").write_text("{}")
    cmd = [*_CLI, "demo", "--out", str(out), "--laps", "1", "--track", "halvorsund"]
    proc = subprocess.Popen(cmd, cwd=tmp_path, env=_env(), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    time.sleep(delay)
    proc.send_signal(sig)
    proc.communicate(timeout=300)
    for d in [out, *(p for p in out.rglob("*") if p.is_dir())]:
        assert [p.name for p in d.iterdir() if ".tmp-" in p.name] == [], d
