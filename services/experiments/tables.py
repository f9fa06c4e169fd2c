"""Plain-text tables and CDF plots shared by the reproductions."""

from __future__ import annotations

import math
import platform
from collections.abc import Sequence


def cpu_model() -> str:
    """The CPU's model name (``/proc/cpuinfo``), else what :mod:`platform` knows, for benchmark headers."""
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as f:
            return next(x.split(":", 1)[1].strip() for x in f if x.startswith("model name"))
    except (OSError, StopIteration):
        return platform.processor() or platform.machine() or "unknown CPU"


def fmt(value, digits: int = 2) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "—"
    if isinstance(value, float):
        return f"{value:.{digits}f}"
    return str(value)


def markdown_table(header: Sequence[str], rows: Sequence[Sequence]) -> str:
    """A GitHub-flavoured markdown table (also readable in a terminal)."""
    cells = [[str(h) for h in header]] + [[fmt(v) for v in row] for row in rows]
    width = [max(len(r[c]) for r in cells) for c in range(len(header))]
    lines = ["| " + " | ".join(c.ljust(w) for c, w in zip(cells[0], width, strict=True)) + " |",
             "|" + "|".join("-" * (w + 2) for w in width) + "|"]
    lines += ["| " + " | ".join(c.ljust(w) for c, w in zip(r, width, strict=True)) + " |" for r in cells[1:]]
    return "\n".join(lines)


def can_plot() -> bool:
    """True when matplotlib (the ``plot`` extra) is installed."""
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        return False
    return True


def plot_cdfs(path, series: dict, xlabel: str, title: str, xmax: float | None = None,
              marks: dict | None = None) -> bool:
    """Write a PNG with one empirical CDF per series; False when matplotlib is not installed.

    ``marks`` (label → x) adds dashed vertical lines, e.g. the paper's medians.
    """
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return False
    import numpy as np

    fig, ax = plt.subplots(figsize=(5.5, 3.8), dpi=120)
    for label, values in series.items():
        v = np.sort(np.asarray([x for x in values if x is not None and not math.isnan(x)]))
        if len(v):
            ax.step(v, np.arange(1, len(v) + 1) / len(v), where="post", label=label)
    for i, (label, x) in enumerate((marks or {}).items()):
        ax.axvline(x, ls="--", lw=1, color=f"C{(i + len(series)) % 10}", label=label)
    ax.set_xlabel(xlabel)
    ax.set_ylabel("CDF")
    ax.set_ylim(0, 1.01)
    if xmax is not None:
        ax.set_xlim(0, xmax)
    ax.grid(alpha=0.3)
    ax.set_title(title, fontsize=10)
    ax.legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return True


def plot_bands(path, xs, series: dict, xlabel: str, ylabel: str, title: str) -> bool:
    """Median with p10–p90 error bars per series; False when matplotlib is not installed."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return False
    fig, ax = plt.subplots(figsize=(5.5, 3.8), dpi=120)
    for n, (label, (med, lo, hi)) in enumerate(series.items()):
        x = [v + 0.08 * (n - (len(series) - 1) / 2) for v in xs]
        ax.errorbar(x, med, yerr=[[m - a for m, a in zip(med, lo, strict=True)],
                                  [b - m for m, b in zip(med, hi, strict=True)]],
                    marker="o", capsize=3, label=label)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_xticks(list(xs))
    ax.grid(alpha=0.3)
    ax.set_title(title, fontsize=10)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return True
