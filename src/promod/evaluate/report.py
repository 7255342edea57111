"""A self-contained HTML report: headings, tables and figures embedded as PNG.

Reports are artifacts: written to a temporary name beside the target and renamed, so an
interrupted run never leaves half a report.
"""

from __future__ import annotations

import base64
import html
import io
from dataclasses import dataclass, field
from pathlib import Path

from matplotlib.figure import Figure

from promod._io import write_atomic

__all__ = ["Report", "write_atomic"]

_STYLE = """
body { font-family: system-ui, sans-serif; margin: 2em auto; max-width: 1100px; color: #222; }
h1 { font-size: 1.6em; } h2 { font-size: 1.25em; margin-top: 1.6em; border-bottom: 1px solid #ccc; }
table { border-collapse: collapse; margin: 0.8em 0; }
td, th { border: 1px solid #ccc; padding: 0.25em 0.7em; text-align: right; }
th { background: #f3f3f3; } td:first-child, th:first-child { text-align: left; }
img { max-width: 100%; } p.note { color: #555; }
figure { margin: 1em 0 1.6em 0; } figcaption, p.caption { color: #333; font-size: 0.92em; margin-top: 0.3em;
  border-left: 3px solid #b33; padding-left: 0.6em; }
"""


@dataclass
class Report:
    """An HTML report built section by section, then written once."""

    title: str
    _parts: list[str] = field(default_factory=list)

    def heading(self, text: str) -> None:
        self._parts.append(f"<h2>{html.escape(text)}</h2>")

    def paragraph(self, text: str) -> None:
        self._parts.append(f"<p class='note'>{html.escape(text)}</p>")

    def table(self, header: list[str], rows: list[list[object]]) -> None:
        head = "".join(f"<th>{html.escape(str(h))}</th>" for h in header)
        body = "".join("<tr>" + "".join(f"<td>{html.escape(_fmt(v))}</td>" for v in row) + "</tr>" for row in rows)
        self._parts.append(f"<table><tr>{head}</tr>{body}</table>")

    def figure(self, fig: Figure, *, alt: str, dpi: int = 110, caption: str | None = None) -> None:
        """The figure as an embedded PNG; `caption` says what to look at (below the image)."""
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=dpi, bbox_inches="tight")
        data = base64.b64encode(buf.getvalue()).decode("ascii")
        img = f"<img alt='{html.escape(alt)}' src='data:image/png;base64,{data}'>"
        if caption is None:
            self._parts.append(img)
        else:
            self._parts.append(f"<figure>{img}<figcaption>{html.escape(caption)}</figcaption></figure>")

    def caption(self, text: str) -> None:
        """A caption for the figure just added (what to look at in it)."""
        self._parts.append(f"<p class='caption'>{html.escape(text)}</p>")

    def to_html(self) -> str:
        title = html.escape(self.title)
        return (
            f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>{title}</title>"
            f"<style>{_STYLE}</style></head><body><h1>{title}</h1>" + "\n".join(self._parts) + "</body></html>"
        )

    def write(self, path: Path) -> Path:
        write_atomic(Path(path), self.to_html())
        return Path(path)


def _fmt(v: object) -> str:
    if isinstance(v, float):
        return f"{v:.3f}" if abs(v) < 1000 else f"{v:.1f}"
    return str(v)
