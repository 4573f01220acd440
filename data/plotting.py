"""Plots of maps and scenes (matplotlib). They work headless: with no display matplotlib
falls back to Agg, and the backend is never forced, so notebooks keep theirs.

The map style follows the INTERACTION dataset's own visualiser: grey background,
curbstones black, lane markings white (dashed where dashed), virtual lines blue dotted,
stop lines thick white. Every function takes an optional ``ax`` and returns it; nothing
calls ``plt.show()``.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.patches import Polygon

from .maps import RoadMap
from .outputs import write_atomic

EGO_COLOR, OPPONENT_COLOR = "tab:blue", "tab:red"

LINE_STYLES = {
    "curbstone": dict(color="black", linewidth=1.0),
    "road_border": dict(color="black", linewidth=1.0),
    "guard_rail": dict(color="black", linewidth=1.0),
    "line_thin": dict(color="white", linewidth=1.0),
    "line_thick": dict(color="white", linewidth=2.0),
    "stop_line": dict(color="white", linewidth=3.0),
    "pedestrian_marking": dict(color="white", linewidth=1.0, dashes=(5, 10)),
    "bike_marking": dict(color="white", linewidth=1.0, dashes=(5, 10)),
    "virtual": dict(color="blue", linewidth=1.0, dashes=(2, 5)),
}


def _style(kind: str, subtype: str) -> dict | None:
    style = LINE_STYLES.get(kind)
    if style is None:
        return None
    style = dict(style)
    if kind in ("line_thin", "line_thick") and subtype == "dashed":
        style["dashes"] = (10, 10)
    return style


def new_axes(ax=None, size=(8, 8)):
    if ax is not None:
        return ax
    _, ax = plt.subplots(figsize=size)
    return ax


def plot_map(road_map: RoadMap, ax=None, fill_lanes: bool = True):
    """Lanelets (filled) and their boundaries in the dataset visualiser's style."""
    ax = new_axes(ax)
    ax.set_facecolor("lightgrey")
    if fill_lanes:
        for lane in road_map.lanes:
            ax.add_patch(Polygon(lane.polygon, closed=True, facecolor="#a9a9a9",
                                 edgecolor="none", zorder=1))
    if road_map.lines:
        drawn = [(ln.type, ln.subtype, ln.points) for ln in road_map.lines]
    else:
        drawn = [(k, "solid", pts) for lane in road_map.lanes
                 for k, pts in ((lane.left_type, lane.left), (lane.right_type, lane.right))]
    for kind, subtype, pts in drawn:
        style = _style(kind, subtype)
        if style is not None and len(pts) >= 2:
            ax.plot(pts[:, 0], pts[:, 1], zorder=5, **style)
    x0, x1, y0, y1 = road_map.bounds()
    ax.set_xlim(x0 - 2, x1 + 2)
    ax.set_ylim(y0 - 2, y1 + 2)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    return ax


def box_corners(x: float, y: float, psi: float, length: float, width: float) -> np.ndarray:
    """Corners ``[4, 2]`` of an oriented vehicle box centred at (x, y)."""
    c, s = np.cos(psi), np.sin(psi)
    half = np.array([[1, 1], [1, -1], [-1, -1], [-1, 1]]) * [length / 2, width / 2]
    return np.array([x, y]) + half @ np.array([[c, s], [-s, c]])


def plot_box(ax, x, y, psi, length, width, *, color, alpha=0.9, label=None, zorder=20):
    ax.add_patch(Polygon(box_corners(x, y, psi, length, width), closed=True,
                         facecolor=color, edgecolor="black", alpha=alpha, label=label,
                         zorder=zorder))


def plot_scene(scene, ax=None, margin_m: float = 25.0, checked=(), obstacles=()):
    """Map, both vehicles at the start frame, paths, interaction point, history, future,
    and the traffic at the start frame (:func:`plot_traffic`: ``checked`` ids orange,
    ``obstacles`` dotted)."""
    ax = new_axes(ax)
    if scene.road_map is not None:
        plot_map(scene.road_map, ax)
    pts = [scene.interaction_point[None]]
    for agent, color, role in ((scene.ego, EGO_COLOR, "ego"),
                               (scene.opponent, OPPONENT_COLOR, "opponent")):
        p = agent.path.points
        ax.plot(p[:, 0], p[:, 1], color=color, linewidth=0.8, alpha=0.6, zorder=8)
        h, f = agent.history, agent.future
        ax.plot(h[:, 0], h[:, 1], "-o", color=color, markersize=2, linewidth=2, zorder=15)
        if len(f):
            ax.plot(f[:, 0], f[:, 1], "--", color=color, linewidth=1.5, zorder=15)
        t = agent.track
        i = agent.start
        plot_box(ax, t.xy[i, 0], t.xy[i, 1], t.psi[i], t.length, t.width, color=color,
                 label=f"{role} #{t.track_id} ({agent.v0:.1f} m/s)")
        pts += [h, f[:30]] if len(f) else [h]
    plot_traffic(ax, scene.traffic, scene.pair.frame, checked, obstacles)
    ip = scene.interaction_point
    ax.plot(*ip, marker="*", color="gold", markeredgecolor="black", markersize=16,
            zorder=25, linestyle="none", label="interaction point")
    allp = np.concatenate(pts)
    lo, hi = allp.min(0) - margin_m, allp.max(0) + margin_m
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_aspect("equal")
    pr = scene.pair
    ax.set_title(f"file {pr.file:03d} frame {pr.frame}: ego #{pr.ego_id} "
                 f"({pr.leader == 'ego' and 'leader' or 'follower'}) vs "
                 f"opponent #{pr.opponent_id} — {pr.kind}, right of way by {pr.rule}")
    ax.legend(loc="upper right", fontsize=8)
    return ax


TRAFFIC_COLOR, CHECKED_COLOR = "0.6", "tab:orange"


def plot_traffic(ax, tracks, frame: int, checked=(), obstacles=()):
    """The traffic at ``frame``: each track present there as a grey box (orange: its id
    in ``checked``, the vehicles a plan could meet), and each of ``obstacles``
    (:class:`data.traffic.Obstacle`, what the planner checked) as a dashed future."""
    checked = set(checked)
    for tr in tracks:
        if not tr.first_frame <= frame <= tr.last_frame:
            continue
        i = tr.index(frame)
        plot_box(ax, tr.xy[i, 0], tr.xy[i, 1], tr.psi[i], tr.length, tr.width,
                 color=CHECKED_COLOR if tr.track_id in checked else TRAFFIC_COLOR, alpha=0.7,
                 zorder=12)
    for ob in obstacles:
        xy = ob.xy[ob.valid]
        ax.plot(xy[:, 0], xy[:, 1], ":", lw=1, zorder=11,
                color=CHECKED_COLOR if ob.vehicle_id in checked else TRAFFIC_COLOR)
    if any(tr.first_frame <= frame <= tr.last_frame for tr in tracks):
        ax.plot([], [], "s", color=TRAFFIC_COLOR, label="traffic")
        if checked:
            ax.plot([], [], "s", color=CHECKED_COLOR, label="traffic within reach")


def save(ax, path: str | Path, dpi: int = 120) -> Path:
    """Writes the axes' figure atomically (temp file, then rename) and closes it."""
    fig = ax.figure
    try:
        if fig.get_layout_engine() is None:
            fig.tight_layout()
        return write_atomic(path, lambda tmp: fig.savefig(
            tmp, dpi=dpi, format=Path(path).suffix.lstrip(".") or "png"))
    finally:
        plt.close(fig)
