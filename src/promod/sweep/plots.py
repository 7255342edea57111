"""Sensitivity plots of a sweep: lap time against each swept parameter, and the setups ranked.

The driver's lap-to-lap spread is the interval: each setup's point is the median of its completed
laps, its bar the inter-quartile range (the realism target of a racing driver is 0.3–0.6 % of the
median), thin whiskers the fastest and slowest lap. Setups with no completed lap are marked.
"""

from __future__ import annotations

import os
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pyarrow as pa  # noqa: E402

from promod._io import atomic_file  # noqa: E402

__all__ = ["plot_ranking", "plot_sensitivity"]


def _per_setup(table: pa.Table, column: str | None = None):
    names = table.column("setup").to_pylist()
    times = np.array([np.nan if t is None else t for t in table.column("lap_time_s").to_pylist()], dtype=float)
    values = table.column(column).to_pylist() if column else [None] * len(names)
    out = []
    for name in dict.fromkeys(names):
        idx = [i for i, n in enumerate(names) if n == name]
        t = times[idx]
        done = t[np.isfinite(t)]
        out.append((name, values[idx[0]], done, len(idx)))
    return out


def _save(fig, path: Path) -> Path:
    with atomic_file(path, "wb") as fh:
        fig.savefig(fh, format="png", dpi=110)
    plt.close(fig)
    return path


def plot_sensitivity(table: pa.Table, swept: tuple[str, ...], path: str | os.PathLike[str]) -> Path:
    """One panel per swept parameter: median lap time [s] per setup with its IQR and range.

    Setups that share the values of the other swept parameters are one series (a colour and a
    line through their medians), so a grid's interactions show.
    """
    names = list(swept) or [None]
    fig, axes = plt.subplots(1, len(names), figsize=(4.6 * len(names) + 0.6, 4.0), squeeze=False)
    for ax, name in zip(axes[0], names, strict=True):
        rows = _per_setup(table, f"param:{name}" if name else None)
        others = [o for o in names if o is not None and o != name]
        other_cols = {o: table.column(f"param:{o}").to_pylist() for o in others}
        first = {s: i for i, s in reversed(list(enumerate(table.column("setup").to_pylist())))}
        group_of = {r[0]: tuple(other_cols[o][first[r[0]]] for o in others) for r in rows}
        colours = {g: f"C{i % 10}" for i, g in enumerate(dict.fromkeys(group_of.values()))}
        series: dict[tuple, list[tuple[float, float]]] = {}
        for k, (setup, x, done, n) in enumerate(rows):
            xv = float(k) if name is None else (np.nan if x is None else float(x))
            if not np.isfinite(xv):
                continue
            colour = colours[group_of[setup]]
            if done.size:
                q1, med, q3 = np.percentile(done, [25, 50, 75])
                series.setdefault(group_of[setup], []).append((xv, med))
                ax.vlines(xv, done.min(), done.max(), color="0.6", lw=0.8)
                ax.errorbar(xv, med, yerr=[[med - q1], [q3 - med]], fmt="o", color=colour, capsize=4, ms=5)
                if done.size < n:
                    ax.annotate(f"{done.size}/{n}", (xv, med), textcoords="offset points", xytext=(6, 4), fontsize=7)
            else:
                ax.plot([xv], [np.nan])
                ax.annotate(
                    "no lap", (xv, 0.5), xycoords=("data", "axes fraction"), ha="center", color="C3", fontsize=8
                )
        if name is not None:
            for group, pts in series.items():
                pts.sort()
                label = ", ".join(f"{o}={v:g}" for o, v in zip(others, group, strict=True) if v is not None)
                ax.plot(
                    [p[0] for p in pts],
                    [p[1] for p in pts],
                    "-",
                    color=colours[group],
                    lw=1.0,
                    alpha=0.7,
                    label=label or None,
                )
            if others and len(series) > 1:
                ax.legend(fontsize=7, loc="best")
        ax.set_xlabel(name or "setup")
        ax.set_ylabel("lap time [s]")
        ax.grid(alpha=0.3)
        if name is None:
            ax.set_xticks(range(len(rows)), [r[0] for r in rows], rotation=30, ha="right", fontsize=7)
    fig.suptitle("lap time vs setup parameter (median, IQR bar, min–max line)", fontsize=10)
    fig.tight_layout()
    return _save(fig, Path(path))


def plot_ranking(table: pa.Table, path: str | os.PathLike[str]) -> Path:
    """Setups ranked by median lap time (fastest at the top), with IQR and range."""
    rows = _per_setup(table)
    rows.sort(key=lambda r: (not r[2].size, np.median(r[2]) if r[2].size else 0.0))
    fig, ax = plt.subplots(figsize=(7.0, 0.9 + 0.38 * len(rows)))
    for k, (_, _, done, n) in enumerate(rows):
        y = len(rows) - 1 - k
        if done.size:
            q1, med, q3 = np.percentile(done, [25, 50, 75])
            ax.hlines(y, done.min(), done.max(), color="0.6", lw=0.8)
            ax.errorbar(med, y, xerr=[[med - q1], [q3 - med]], fmt="o", color="C0", capsize=4, ms=5)
            ax.annotate(
                f"{med:.2f} s ({done.size}/{n})",
                (med, y),
                textcoords="offset points",
                xytext=(0, 6),
                fontsize=7,
                ha="center",
            )
        else:
            ax.annotate(
                f"no completed lap (0/{n})",
                (0.02, y),
                xycoords=("axes fraction", "data"),
                color="C3",
                fontsize=8,
                va="center",
            )
    ax.set_yticks(range(len(rows)), [r[0] for r in reversed(rows)], fontsize=8)
    ax.set_ylim(-0.7, len(rows) - 0.3)
    ax.set_xlabel("lap time [s]")
    ax.grid(alpha=0.3, axis="x")
    ax.set_title("setups ranked (median lap time, IQR bar, min–max line)", fontsize=10)
    fig.tight_layout()
    return _save(fig, Path(path))
