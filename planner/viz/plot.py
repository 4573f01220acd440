"""The search, drawn like the paper's Fig. 1: explored states over time, coloured by
visits, with the opponent's confidence ranges and the returned plan. Headless; each
function takes an optional array of axes and returns the figure."""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.colors import LogNorm


def plot_plan_map(scene, result, obstacles=(), ax=None):
    """The scene on its map (:func:`data.plotting.plot_scene`, the traffic at the start
    frame) with the planned positions of both agents and the traffic the plan checked
    (orange: within reach of the plan; dotted: the futures checked)."""
    from data.plotting import plot_scene
    ax = plot_scene(scene, ax, checked=result.near_ids, obstacles=obstacles)
    ax.title.set_fontsize(8)
    for xy, color, who in ((result.ego_xy, "navy", "ego"),
                           (result.opponent_xy, "darkred", "opponent")):
        ax.plot(xy[:, 0], xy[:, 1], "-o", color=color, ms=3, lw=2, zorder=30,
                label=f"{who} plan")
    ax.legend(loc="upper right", fontsize=7)
    return ax


GROUP_COLORS = ("navy", "darkred", "darkgreen", "purple")


def plot_group_plan(gs, result, obstacles=(), ax=None):
    """A group of M on its map: each member's box at the start, its path and planned
    positions, and the traffic (checked vehicles orange, checked futures dotted)."""
    from data.plotting import new_axes, plot_box, plot_map, plot_traffic
    ax = new_axes(ax)
    if gs.road_map is not None:
        plot_map(gs.road_map, ax)
    frame = gs.group.frame
    plot_traffic(ax, gs.traffic, frame, result.near_ids, obstacles)
    pts = []
    for i, (a, xy) in enumerate(zip(gs.agents, result.xy)):
        color = GROUP_COLORS[i % len(GROUP_COLORS)]
        t = a.track
        ax.plot(*a.path.points.T, color=color, lw=0.8, alpha=0.5, zorder=8)
        plot_box(ax, t.xy[a.start, 0], t.xy[a.start, 1], t.psi[a.start], t.length, t.width,
                 color=color, label=f"#{t.track_id} (order {i})")
        ax.plot(xy[:, 0], xy[:, 1], "-o", color=color, ms=3, lw=2, zorder=30)
        pts.append(xy)
    allp = np.concatenate(pts)
    lo, hi = allp.min(0) - 25, allp.max(0) + 25
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_aspect("equal")
    ax.set_title(f"{result.method} ({result.heuristic}), frame {frame}: max depth "
                 f"{result.max_depth}, {'safe' if result.safe else 'UNSAFE'}", fontsize=9)
    ax.legend(loc="upper right", fontsize=7)
    return ax


def plot_search(tree, result, ranges=None, cfg=None, axes=None, max_points: int = 20000,
                scene=None, obstacles=()):
    """Three panels: ego s(t), opponent s(t), opponent v(t) of every ego-layer node; with
    ``scene`` a fourth, first, :func:`plot_plan_map`."""
    if axes is None:
        fig, axes = plt.subplots(1, 4 if scene is not None else 3,
                                 figsize=(20 if scene is not None else 15, 4.5),
                                 layout="constrained")
    if scene is not None:
        plot_plan_map(scene, result, obstacles, axes[0])
        axes = axes[1:]
    fig = axes[0].figure
    a = tree.arrays
    n = tree.nodes
    d = a.depth[:n]
    sel = np.flatnonzero((d % 2 == 0) & (d > 0))
    if len(sel) > max_points:  # the most visited nodes carry the picture
        sel = sel[np.argsort(a.visits[sel])[-max_points:]]
    dt = cfg.dt if cfg is not None else 0.5
    t = d[sel] // 2 * dt
    rng = np.random.default_rng(0)
    jitter = rng.uniform(-0.08, 0.08, len(sel)) * dt
    st, vis = a.state[sel], np.maximum(a.visits[sel], 1)  # [n, M, 2]
    plan_st = result.states  # [N + 1, M, 2]
    s0 = plan_st[0]
    panels = ((st[:, 0, 0] - s0[0, 0], plan_st[:, 0, 0] - s0[0, 0], "ego s - s0 [m]"),
              (st[:, 1, 0] - s0[1, 0], plan_st[:, 1, 0] - s0[1, 0], "opponent s - s0 [m]"),
              (st[:, 1, 1], plan_st[:, 1, 1], "opponent v [m/s]"))
    norm = LogNorm(vmin=1, vmax=max(2, vis.max()))
    tt = np.arange(len(result.states)) * dt
    for ax, (y, plan_y, label) in zip(axes, panels):
        sc = ax.scatter(t + jitter, y, c=vis, cmap="viridis", norm=norm, s=6, alpha=0.7)
        ax.plot(tt, plan_y, "-o", color="crimson", linewidth=2, label="plan")
        ax.set_xlabel("t [s]")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    if ranges is not None and ranges.k and ranges.space == "sv":
        cov = np.linalg.inv(ranges.inv.reshape(*ranges.inv.shape[:2], 2, 2))
        half = np.sqrt(cfg.rho * np.stack([cov[..., 0, 0], cov[..., 1, 1]], -1))
        for i in range(ranges.k):
            for col, ax, off in ((0, axes[1], s0[1, 0]), (1, axes[2], 0.0)):
                ax.errorbar(tt[1:] + 0.03 * (i - ranges.k / 2), ranges.mean[i, :, col] - off,
                            yerr=half[i, :, col], fmt="none", ecolor="orange", alpha=0.8,
                            capsize=2, label="confidence ranges" if i == 0 else None)
    axes[1].legend(loc="upper left", fontsize=8)
    fig.colorbar(sc, ax=list(axes), label="visits", shrink=0.85)
    fig.suptitle(f"{result.method} ({result.heuristic}), {result.iterations} iterations: "
                 f"max depth {result.max_depth}, {result.nodes} nodes, ego R "
                 f"{result.ego_reward:.2f}, {'safe' if result.safe else 'UNSAFE'}")
    return fig
