"""Closed-loop figures: a time-lapse of both cars (earlier steps more transparent), speed
curves, and the gamma estimate against the truth; and a headless animation (GIF with
Pillow, MP4 with the ffmpeg of ``imageio-ffmpeg``). The replayed traffic is drawn grey,
the vehicles the ego's planner checked (within reach of its plan) orange, any vehicle a
planned car hit with a red edge."""

from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.patches import Polygon

from data.outputs import write_atomic

COLORS = ("tab:blue", "tab:red", "tab:green", "tab:purple")
NAMES = ("ego", "opponent")
TRAFFIC, CHECKED = "0.6", "tab:orange"


def _traffic_at(res, k: int):
    """``[(polygon [4, 2], face colour, edge colour)]`` of the traffic present at step
    ``k`` (checked: within reach of the ego's plan at step ``k``; the last step takes
    the previous one's)."""
    near = set(res.traffic_near[min(k, len(res.traffic_near) - 1)]) if res.traffic_near \
        else set()
    hit = set(res.traffic_outcome.get("traffic_hit", ()))
    out = []
    for i, vid in enumerate(res.traffic_ids):
        xy, h = res.traffic_xy[k, i], res.traffic_heading[k, i]
        if not np.isfinite(xy).all():
            continue
        out.append((_box(*xy, h, *res.traffic_size[i]), CHECKED if vid in near else TRAFFIC,
                    "red" if vid in hit else "black"))
    return out


def _box(x, y, h, length, width):
    c, s = np.cos(h), np.sin(h)
    half = np.array([[1, 1], [1, -1], [-1, -1], [-1, 1]]) * [length / 2, width / 2]
    return np.array([x, y]) + half @ np.array([[c, s], [-s, c]])


def _view(ax, res, margin=12.0):
    pts = res.xy.reshape(-1, 2)
    lo, hi = pts.min(0) - margin, pts.max(0) + margin
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_aspect("equal")


def _timelapse(ax, res, sizes, road_map, every: int, names) -> None:
    """The map with every planned car's box every ``every`` steps (earlier ones fainter)
    and the replayed traffic."""
    from data.plotting import plot_map
    if road_map is not None:
        plot_map(road_map, ax)
    n, m = res.xy.shape[:2]
    for k in range(0, n, every):
        alpha = 0.15 + 0.85 * k / max(1, n - 1)
        for a in range(m):
            ax.add_patch(Polygon(_box(*res.xy[k, a], res.heading[k, a], *sizes[a]),
                                 closed=True, facecolor=COLORS[a % len(COLORS)],
                                 edgecolor="black", alpha=alpha, zorder=20))
        for poly, face, edge in _traffic_at(res, k):
            ax.add_patch(Polygon(poly, closed=True, facecolor=face, edgecolor=edge,
                                 alpha=0.5 * alpha, zorder=18))
    for a in range(m):
        ax.plot(res.xy[:, a, 0], res.xy[:, a, 1], color=COLORS[a % len(COLORS)], lw=1,
                label=names[a], zorder=21)
    if len(res.traffic_ids):
        ax.plot([], [], "s", color=TRAFFIC, label="traffic (log replay)")
        ax.plot([], [], "s", color=CHECKED, label="traffic checked by the ego")
    _view(ax, res)
    ax.legend(loc="upper right", fontsize=8)


def _axes(axes):
    if axes is None:
        fig = plt.figure(figsize=(15, 5), layout="constrained")
        axes = [fig.add_subplot(1, 3, i + 1) for i in range(3)]
    return axes[0].figure, axes


def plot_closed_loop(res, sizes, road_map=None, axes=None, every: int = 5):
    """``sizes``: ((length, width) of ego, of opponent). Returns the figure."""
    fig, axes = _axes(axes)
    _timelapse(axes[0], res, sizes, road_map, every, NAMES)
    dt = float(res.t[1] - res.t[0]) if len(res.t) > 1 else 0.0
    axes[0].set_title(f"time-lapse (every {every * dt:.1f} s); first through: "
                      f"{res.first_through}")
    for a in (0, 1):
        axes[1].plot(res.t, res.v[:, a], color=COLORS[a], label=NAMES[a])
    axes[1].set_xlabel("t [s]")
    axes[1].set_ylabel("speed [m/s]")
    axes[1].grid(alpha=0.3)
    axes[1].legend()
    axes[2].plot(res.t, res.gamma_estimate, color="tab:purple", label="estimate")
    axes[2].axhline(res.gamma_opponent, color="black", ls="--", label="truth")
    axes[2].set_ylim(-0.05, 1.05)
    axes[2].set_xlabel("t [s]")
    axes[2].set_ylabel("opponent gamma")
    axes[2].grid(alpha=0.3)
    axes[2].legend()
    hits = res.traffic_outcome.get("traffic_collisions", 0)
    fig.suptitle(f"gamma ego {res.gamma_ego}, opponent {res.gamma_opponent}: "
                 f"{'COLLISION' if res.collision else 'no collision'}, min distance "
                 f"{res.min_distance_m:.1f} m"
                 + (f"; {len(res.traffic_ids)} traffic vehicles, {hits} traffic collisions"
                    if len(res.traffic_ids) else ""))
    return fig


def plot_group_loop(res, sizes, names, road_map=None, axes=None, every: int = 5):
    """A group's loop (:class:`planner.loop.SimResult` of M agents): the time-lapse, the
    speeds and the ego's estimate of each follower against its truth."""
    fig, axes = _axes(axes)
    _timelapse(axes[0], res, sizes, road_map, every, names)
    axes[0].set_title("time-lapse; order through the interaction points: "
                      + (" > ".join(names[i] for i in res.order) or "none"), fontsize=9)
    for a, name in enumerate(names):
        color = COLORS[a % len(COLORS)]
        axes[1].plot(res.t, res.v[:, a], color=color, label=name)
        if a:
            axes[2].plot(res.t, res.estimates[:, a - 1], color=color, label=f"{name} estimate")
            axes[2].axhline(res.gammas[a], color=color, ls="--", lw=1)
    axes[1].set_xlabel("t [s]")
    axes[1].set_ylabel("speed [m/s]")
    axes[2].set_ylim(-0.05, 1.05)
    axes[2].set_xlabel("t [s]")
    axes[2].set_ylabel("gamma (dashed: truth)")
    for ax in axes[1:]:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(f"gammas {list(res.gammas)}: {'COLLISION' if res.collision else 'no collision'}"
                 f", min distance {res.min_distance_m:.1f} m; {len(res.traffic_ids)} traffic "
                 f"vehicles, {res.traffic_outcome.get('traffic_collisions', 0)} traffic "
                 "collisions")
    return fig


def animate(res, sizes, path: str | Path, road_map=None, fps: int = 10) -> Path:
    """Writes an animation of the run (a pair's or a group's loop; ``.gif`` or ``.mp4``)
    atomically."""
    from matplotlib import animation

    from data.plotting import plot_map
    path = Path(path)
    fig, ax = plt.subplots(figsize=(6, 6))
    if road_map is not None:
        plot_map(road_map, ax)
    _view(ax, res)
    m = res.xy.shape[1]
    boxes = [ax.add_patch(Polygon(_box(*res.xy[0, a], res.heading[0, a], *sizes[a]),
                                  closed=True, facecolor=COLORS[a % len(COLORS)],
                                  edgecolor="black", zorder=20)) for a in range(m)]
    label = ax.set_title("")
    others = []

    def draw(k):
        for a in range(m):
            boxes[a].set_xy(_box(*res.xy[k, a], res.heading[k, a], *sizes[a]))
        while others:
            others.pop().remove()
        for poly, face, edge in _traffic_at(res, k):
            others.append(ax.add_patch(Polygon(poly, closed=True, facecolor=face,
                                               edgecolor=edge, zorder=18)))
        est = res.estimates[k]
        label.set_text(f"t = {res.t[k]:.1f} s   v = "
                       + " / ".join(f"{v:.1f}" for v in res.v[k]) + " m/s   gamma estimate "
                       + " / ".join(f"{e:.2f}" for e in est))
        return boxes

    anim = animation.FuncAnimation(fig, draw, frames=len(res.t), blit=False)
    if path.suffix.lower() == ".mp4":
        import imageio_ffmpeg
        plt.rcParams["animation.ffmpeg_path"] = imageio_ffmpeg.get_ffmpeg_exe()
        writer = animation.FFMpegWriter(fps=fps)
    else:
        writer = animation.PillowWriter(fps=fps)
    try:
        return write_atomic(path, lambda tmp: anim.save(str(tmp), writer=writer))
    finally:
        plt.close(fig)
