"""The mined pairs a run picks and the files they come from: pair selection over a split's
files (round-robin), a pair's JSON and its scene (files cached per process). What the
experiments, the environment and the law's tooling pick their pairs with.
"""

from __future__ import annotations

from functools import lru_cache

from tqdm import tqdm

from data.dataset import Dataset
from data.errors import DataError
from data.mining import InteractionPair, prepare_agents
from data.scene import build_scene

from . import sources


def select_pairs(data_root: str, scenario: str, split: str, n_pairs: int,
                 pick=None, what: str = "pairs", mining=None, strict: bool = True
                 ) -> list[dict]:
    """``n_pairs`` mined pairs whose order is open (a crossing or a merge,
    :data:`phmcts.wiring.sources.ORDER_OPEN_MINING`) taken round-robin over the split's files (in
    file order, each file's pairs in mining order), as JSON dicts with the scenario added.
    ``pick(pair, file_data, prepared) -> pair | None`` first filters the pairs and may
    re-time them (``prepared``: the file's :func:`data.mining.prepare_agents`, made once
    for mining and picking; ``what`` names the pairs in the error raised when too few
    are left, unless ``strict`` is off: then as many as there are, at least one;
    ``mining``: another miner, e.g. of other kinds)."""
    ds = Dataset.open(data_root)
    files = ds.split_files(scenario, split)
    if not files:
        raise DataError(f"the {split} split of {scenario} has no files")
    per_file = []
    for f in tqdm(files, desc="mining", unit="file", disable=None):
        fd = sources.load_file(data_root, scenario, f)
        prepared = prepare_agents(fd.tracks)
        mined = sources.mined(fd, mining or sources.ORDER_OPEN_MINING, prepared)
        picked = mined if pick is None else [pick(p, fd, prepared) for p in mined]
        per_file.append([p for p in picked if p is not None])
    chosen = round_robin(per_file, n_pairs)
    if len(chosen) < (n_pairs if strict else 1):
        raise DataError(f"only {len(chosen)} {what} in the {split} split of {scenario} "
                        f"({n_pairs if strict else 1} asked for)")
    return [p.to_json() | {"scenario": scenario, "case_id": p.case_id}
            for p in chosen[:n_pairs]]


def round_robin(per_file: list[list], n: int) -> list:
    """Up to ``n`` items taken round-robin over the files' lists (the first of every
    file, then the second, ...)."""
    chosen, k = [], 0
    while len(chosen) < n and any(k < len(p) for p in per_file):
        chosen += [p[k] for p in per_file if k < len(p)]
        k += 1
    return chosen[:n]


def pair_from_json(d: dict) -> InteractionPair:
    keys = InteractionPair.__dataclass_fields__
    fields = {k: d[k] for k in keys if k in d}
    fields["interaction_point"] = tuple(d["interaction_point"])
    return InteractionPair(**fields)


@lru_cache(maxsize=16)
def file_data(data_root: str, scenario: str, file: int):
    """A track file with its map, cached per process (the jobs of one file share it)."""
    return sources.load_file(data_root, scenario, file)


def scene_for(job: dict):
    """``(file data, scene)`` of a job's pair (files cached per process)."""
    pair = pair_from_json(job["pair"])
    fd = file_data(job["data_root"], job["pair"]["scenario"], pair.file)
    return fd, build_scene(fd.tracks, pair, fd.road_map)
