"""Convergence plot of a Lyapunov spectrum: running estimates against time (matplotlib, Agg back end)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from pneutele_gym.stability.core.record import LyapunovResult


def convergence_plot(result: LyapunovResult, path: str | Path, *, title: str | None = None,
                     reference: Any = None, reference_label: str = "reference") -> Path:
    """Write a PNG of the running exponent estimates and return its path.

    Left: the running estimates lambda_i(t) (a symmetric-log axis when the exponents span decades), with
    ``reference`` (optional, same length as the exponents, e.g. published values) as dashed lines that have
    their own legend entry (``reference_label``).
    Right: the final exponents with their 95 % intervals, and the resolution band ``+-resolution`` of the
    verdict; the legend sits outside the axes so that it hides no exponent.
    """
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(12, 4.8), gridspec_kw={"width_ratios": [3, 1.2]})
    t = result.times
    finite = np.isfinite(result.exponents)
    vals = np.abs(result.exponents[finite])
    wide = bool(vals.size) and float(vals.max()) > 50.0 * max(float(np.median(vals)), 1e-3)
    for i in range(result.exponents.size):
        if not finite[i]:
            continue
        ax.plot(t, result.running[:, i], lw=1.2, label=f"$\\lambda_{{{i + 1}}}$ = {result.exponents[i]:.4g}")
    if reference is not None:
        for j, r in enumerate(np.asarray(reference, dtype=float).reshape(-1)):
            ax.axhline(r, color="k", ls="--", lw=0.7, label=reference_label if j == 0 else None)
    ax.set_xscale("log")
    if wide:  # exponents spanning decades (e.g. -0.1 next to -1e4): symmetric-log axis
        ax.set_yscale("symlog", linthresh=1.0)
    ax.set_xlabel("elapsed time after transient [s]" if result.units == "1/s" else "iterations after transient")
    ax.set_ylabel(f"running estimate [{result.units}]")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, ncol=2, loc="best")
    idx = np.arange(result.exponents.size)[finite]
    lam = result.exponents[finite]
    ci = result.ci95[finite]
    err = np.vstack([lam - ci[:, 0], ci[:, 1] - lam])
    ax2.axvspan(-result.resolution, result.resolution, color="0.85", label=f"+-resolution ({result.resolution:g})")
    ax2.errorbar(lam, idx + 1, xerr=np.nan_to_num(err), fmt="o", ms=4, capsize=3, label="95 % interval")
    ax2.axvline(0.0, color="k", lw=0.7)
    if wide:
        ax2.set_xscale("symlog", linthresh=1.0)
    ax2.set_yticks(idx + 1)
    ax2.tick_params(axis="x", labelrotation=40, labelsize=8)  # symlog ticks (-1e4 .. 1e4) would overlap flat
    ax2.set_yticklabels([f"$\\lambda_{{{i + 1}}}$" for i in idx])
    if idx.size:
        ax2.set_ylim(float(idx.max()) + 1.5, 0.5)
    ax2.set_xlabel(f"final estimate [{result.units}]")
    ax2.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.18), ncol=1, frameon=False)
    fig.suptitle(title or f"Lyapunov spectrum: {result.verdict}", fontsize=10)
    fig.tight_layout()
    fig.savefig(out, dpi=120)
    plt.close(fig)
    return out
