"""A pair's joint modes beside the recorded futures (headless; takes optional ``axes``)."""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np

COLORS = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown")


def plot_joint_modes(panels, gt: np.ndarray, start: np.ndarray, road_map=None, axes=None):
    """One panel per ``(title, JointPrediction)`` of ``panels``: each joint mode's two
    trajectories in one colour (solid: the leader, dashed: the follower; width by its
    probability), the recorded futures ``gt [2, T, 2]`` in black and the present
    ``start [2, 2]``; ``road_map`` drawn under them where given. Returns the figure."""
    from data.plotting import plot_map
    if axes is None:
        _, axes = plt.subplots(1, len(panels), figsize=(6 * len(panels), 6))
    axes = np.atleast_1d(axes)
    pts = np.concatenate([gt.reshape(-1, 2)] + [jp.modes.reshape(-1, 2) for _, jp in panels])
    lo, hi = pts.min(0) - 5, pts.max(0) + 5
    for ax, (title, jp) in zip(axes, panels):
        if road_map is not None:
            plot_map(road_map, ax)
        order = np.argsort(-jp.probs, kind="stable")
        for rank, j in enumerate(order):
            color = COLORS[rank % len(COLORS)]
            width = 0.8 + 4 * jp.probs[j]
            for a, style in ((0, "-"), (1, "--")):
                path = np.vstack([start[a], jp.modes[j, a]])
                ax.plot(*path.T, style, color=color, lw=width, alpha=0.8,
                        label=f"p = {jp.probs[j]:.2f}" if a == 0 else None)
        for a in range(2):
            ax.plot(*np.vstack([start[a], gt[a]]).T, color="black", lw=2,
                    label="recorded" if a == 0 else None)
            ax.plot(*start[a], "ko")
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        ax.set_aspect("equal")
        ax.locator_params(nbins=5)
        ax.set_title(title, fontsize=9)
        ax.legend(fontsize=7, loc="best")
    return axes[0].figure
