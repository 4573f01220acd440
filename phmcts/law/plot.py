"""The learned law's figures: the calibration histogram of ``evaluate-law``."""

from __future__ import annotations

import numpy as np

from data.plotting import new_axes


def plot_calibration(records: list[dict], times: list[str], bins: int = 5, ax=None):
    """Histograms of the truth's randomised rank ``u`` in the posterior, one per time of
    ``times`` (keys of ``records[i]["u"]`` by position), against the uniform count."""
    ax = new_axes(ax, (6, 4))
    width = 1.0 / bins / (len(times) + 1)
    for i, t in enumerate(times):
        u = np.array([r["u"][i] for r in records])
        hist = np.histogram(u, bins=bins, range=(0, 1))[0]
        ax.bar(np.arange(bins) / bins + (i + 0.5) * width, hist, width=width,
               label=f"at {t} s", align="edge")
    ax.axhline(len(records) / bins, color="black", ls="--", lw=1, label="uniform")
    ax.set_xlabel("rank of the truth in the posterior, u")
    ax.set_ylabel("loops")
    ax.legend(fontsize=8)
    return ax
