"""Where scenes come from: a dataset folder or the embedded synthetic roundabout."""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from data.dataset import Dataset
from data.errors import DataError
from data.maps import RoadMap, check_covers, load_map
from data.mining import ORDER_OPEN, InteractionPair, MiningConfig, mine_pairs
from data.scene import Scene, build_scene
from data.synthetic import SyntheticConfig, generate
from data.tracks import TrackTable, load_tracks


@dataclass(frozen=True)
class FileData:
    """One track file with its scenario's map (``None`` where the map is absent)."""

    scenario: str
    file: int
    tracks: TrackTable
    road_map: RoadMap | None


@lru_cache(maxsize=8)
def _map(path: str) -> RoadMap:
    return load_map(path)


def load_file(data_root: str, scenario: str, file: int) -> FileData:
    ds = Dataset.open(data_root)
    ds.check_scenario(scenario)
    path = ds.track_file(scenario, file)
    tracks = load_tracks(path)
    map_path = ds.map_path(scenario)
    road_map = _map(str(map_path)) if map_path else None
    if road_map is not None:
        check_covers(road_map, np.stack([tracks.columns["x"], tracks.columns["y"]], 1),
                     str(path))
    return FileData(scenario, file, tracks, road_map)


CONTESTED_GAP_S = 1.0


def synthetic_scene(seed: int, contested: bool = False):
    """The synthetic roundabout of ``seed`` (a :class:`data.synthetic.SyntheticScene`).
    ``contested``: the entering car is generated ``CONTESTED_GAP_S`` behind the
    circulating one (instead of 1.5-2.5 s), which puts the two, at their start-frame
    speeds, within about 0.1 s of each other at the merge (see
    :func:`data.mining.constant_velocity_gap_s`): someone has to give way, so the closed
    loop's outcome can depend on the drivers' styles rather than on who arrives first."""
    cfg = SyntheticConfig(gap_s=(CONTESTED_GAP_S, CONTESTED_GAP_S)) if contested else None
    return generate(np.random.default_rng(seed), cfg)


def synthetic_file(seed: int, contested: bool = False) -> FileData:
    """:func:`synthetic_scene` as the loaders' :class:`FileData`."""
    scene = synthetic_scene(seed, contested)
    return FileData("synthetic", 0, scene.tracks(), scene.road_map)


ORDER_OPEN_MINING = MiningConfig(kinds=ORDER_OPEN)
"""The miner of the experiments, groups and joint evaluation: the conflicts whose order
the drivers decide (a crossing, a merge); in one lane nobody's style changes it."""


def mining_of(kinds: str, **kw) -> MiningConfig:
    """The miner of a ``--kinds`` comma list (one line naming the bad kind otherwise;
    ``kw``: the other :class:`MiningConfig` fields)."""
    from data.mining import KINDS
    names = tuple(k.strip() for k in kinds.split(","))
    bad = [k for k in names if k not in KINDS]
    if bad or not kinds.strip():
        raise DataError(f"--kinds: {', '.join(bad) or 'nothing'} is not among "
                        f"{', '.join(KINDS)}")
    return MiningConfig(kinds=names, **kw)


def mined(fd: FileData, config: MiningConfig | None = None,
          agents: dict | None = None) -> list[InteractionPair]:
    """The file's mined pairs (``agents``: :func:`data.mining.prepare_agents` of it)."""
    return mine_pairs(fd.tracks, fd.file, fd.road_map, config, agents)


def scene_of(fd: FileData, pair_index: int, config: MiningConfig | None = None,
             path_source: str = "recorded") -> Scene:
    """The ``pair_index``-th mined pair of the file as a :class:`Scene`."""
    pair = nth(mined(fd, config), pair_index, fd, ("interaction pairs", "pairs", "--pair"))
    return build_scene(fd.tracks, pair, fd.road_map, path_source)


def nth(items: list, index: int, fd: FileData, names: tuple[str, str, str]):
    """``items[index]`` of a file, or one line saying there are none or naming the range;
    ``names``: what they are, their short name and the flag that chose the index."""
    what, short, flag = names
    if not items:
        raise DataError(f"no {what} in {fd.scenario} file {fd.file:03d}")
    if not 0 <= index < len(items):
        raise DataError(f"{flag} {index} out of range: {fd.scenario} file {fd.file:03d} "
                        f"has {len(items)} {short} (0..{len(items) - 1})")
    return items[index]
