"""``phmcts demo``: the main job on the embedded default (the synthetic roundabout).

Needs no dataset. It generates the synthetic roundabout, writes it in the INTERACTION
release layout, loads it back through the same loaders as real data, mines the
interaction pair, and writes the map and scene figures.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np

from data.dataset import Dataset
from data.maps import load_map
from data.mining import mine_pairs
from data.plotting import plot_map, plot_scene, save
from data.scene import build_scene
from data.synthetic import NAME, generate
from data.tracks import load_tracks


def run_demo(out: Path, seed: int = 0) -> dict:
    t0 = time.perf_counter()
    out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        generate(np.random.default_rng(seed)).write(tmp)
        ds = Dataset.open(tmp)
        road_map = load_map(ds.map_path(NAME))
        tracks = load_tracks(ds.track_file(NAME, 0))
    pairs = mine_pairs(tracks, 0, road_map)
    figures = [str(save(plot_map(road_map), out / "map.png"))]
    lines = [f"synthetic roundabout (seed {seed}): {len(road_map.lanes)} lanelets, "
             f"{len(tracks)} vehicles, {len(pairs)} interaction pair(s)"]
    for k, pair in enumerate(pairs):
        scene = build_scene(tracks, pair, road_map, "auto")
        figures.append(str(save(plot_scene(scene), out / f"scene_{k}.png")))
        lines.append(
            f"pair {k}: ego #{pair.ego_id} ({pair.leader == 'ego' and 'leader' or 'follower'},"
            f" {scene.ego.v0:.1f} m/s, {pair.ego_distance_m:.1f} m / {pair.ego_time_s:.1f} s to "
            f"the interaction point) vs opponent #{pair.opponent_id} ({scene.opponent.v0:.1f} "
            f"m/s, {pair.opponent_distance_m:.1f} m / {pair.opponent_time_s:.1f} s); "
            f"{pair.kind}, right of way by {pair.rule}; paths from {scene.ego.path_source}")
    wall = time.perf_counter() - t0
    lines.append(f"figures: {', '.join(figures)}  ({wall:.1f} s)")
    return {"seed": seed, "pairs": [p.to_json() for p in pairs], "figures": figures,
            "wall_time_s": round(wall, 3), "text": "\n".join(lines)}
