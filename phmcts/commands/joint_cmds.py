"""``phmcts evaluate-joint --protocol multi-agent``: every agent of a case predicted
jointly, scored by the INTERPRET multi-agent track's metrics (issue 47).

The cases are :func:`data.cases.cut_cases`' of the split's files, taken round-robin over
the files (the first of every file, then the second, ...) up to ``--cases``; each
method's six joint modes (:mod:`phmcts.wiring.multi_agent`) are scored by
:func:`data.multi_agent_metrics.case_scores`. The summary gives per method and metric
``{mean, ci95, n}`` over cases and per compared pair ``differences.<a>_minus_<b>`` the
paired mean and 95% interval over the same cases; ``time_per_case_s`` each method's
wall time a case beyond the shared marginals; ``changed_cases`` in how many cases each
game that starts from the learned modes (``game_rescored``, ``game_pooled``,
``game_pairs``) gives another set of modes; with ``--per-case``, ``per_case`` every
case's ``{case, scores.<method>.<metric>}``, so that runs over the same cases (other
heads, say) can be paired.
"""

from __future__ import annotations

import json
import sys
import time

import numpy as np

from data.errors import DataError

METHODS = ("product", "cover_only", "learned", "game", "game_rescored", "game_pooled",
           "game_pairs", "game_taught")
GAMES = (("game", "cover_only"), ("game_rescored", "learned"), ("game_pooled", "learned"),
         ("game_pairs", "learned"), ("game_taught", "learned"))
COMPARED = (("cover_only", "product"), ("learned", "cover_only")) + GAMES


def add_protocol_args(p, positive_int) -> None:
    p.add_argument("--protocol", choices=("pairs", "multi-agent"), default="pairs",
                   help="pairs: mined pairs at their start frames (the default); "
                        "multi-agent: the INTERPRET multi-agent track's cases and metrics")
    p.add_argument("--cases", type=positive_int, default=300,
                   help="multi-agent: how many cases (round-robin over the files)")
    p.add_argument("--split", default="val", help="multi-agent: the files' split")
    p.add_argument("--joint-checkpoint", metavar="PATH[,PATH...]", type=path_list,
                   help="multi-agent: the learned joint predictor, one head or an "
                        "ensemble of heads, comma-separated (default: shipped)")
    p.add_argument("--game-checkpoint", metavar="PATH[,PATH...]", type=path_list,
                   help="multi-agent: the joint predictor taught the game's readings, "
                        "game_taught, one head or several (default: shipped)")
    p.add_argument("--per-case", action="store_true",
                   help="multi-agent: the JSON also lists every case's scores per method "
                        "(per_case), to pair runs over the same cases")


def path_list(text: str) -> list[str]:
    """``"a.pt,b.pt"`` -> ``["a.pt", "b.pt"]`` (an ensemble of joint heads)."""
    import argparse
    paths = [p.strip() for p in text.split(",")]
    if not all(paths):
        raise argparse.ArgumentTypeError(f"an empty path in {text!r}")
    return paths


def select_cases(data_root: str, scenario: str, split: str, n: int, files=None) -> list:
    """``[(file data, case)]``: up to ``n`` cases round-robin over the files (at least one,
    else one line saying so)."""
    from data.cases import cut_cases
    from data.dataset import Dataset, format_file_list

    from ..wiring.pairs import round_robin
    from ..wiring.sources import load_file
    ds = Dataset.open(data_root)
    ds.check_scenario(scenario)
    names = files if files is not None else ds.split_files(scenario, split)
    per_file = []
    for f in names:
        fd = load_file(data_root, scenario, f)
        per_file.append([(fd, c) for c in cut_cases(fd.tracks, f)])
    chosen = round_robin(per_file, n)
    if not chosen:
        where = f"the {split} split" if files is None else f"files {format_file_list(names)}"
        raise DataError(f"no case of three or more fully observed vehicles in {where} of "
                        f"{scenario}")
    return chosen


def case_record(fd, case, index, args, rng) -> dict:
    """One case's scores per method and each method's time (s)."""
    from data import joint_select as js
    from data.multi_agent_metrics import case_scores, truth_collides

    from ..wiring import multi_agent as ma
    t0 = time.perf_counter()
    m = ma.case_marginals(fd, case, args.checkpoint, index)
    rec = {"case": case.to_json(), "agents": case.n, "truth_collides": truth_collides(case),
           "speed": float(case.present[2][case.scored].mean()),
           "marginals_s": time.perf_counter() - t0, "scores": {}, "time_s": {}}
    t = time.perf_counter()
    drawn = js.product_draws(m, rng)
    t_draw = time.perf_counter() - t
    choice = js.cover_of(m, drawn, case.scored)
    t_cover = time.perf_counter() - t
    t = time.perf_counter()
    heads = ma.heads_modes(args.joint_checkpoint, case, m, choice)
    t_heads = time.perf_counter() - t + t_cover
    learned = js.pooled_cover(*heads, case.scored)[0]
    t_learned = time.perf_counter() - t + t_cover
    made = {"product": lambda: js.joint_of(m, js.product_top(m)),
            "cover_only": lambda: js.joint_of(m, choice), "learned": lambda: learned,
            "game": lambda: ma.game(m, case, drawn),
            "game_rescored": lambda: ma.game_rescored(m, case, learned, drawn),
            "game_pooled": lambda: ma.game_pooled(case, heads),
            "game_pairs": lambda: ma.game_pairs(m, case, learned),
            "game_taught": lambda: ma.learned_joint(args.game_checkpoint, case, m, choice,
                                                    "game")[0]}
    base = {"product": 0.0, "cover_only": t_cover, "learned": t_learned,
            "game": t_draw, "game_rescored": t_learned, "game_pooled": t_heads,
            "game_pairs": t_learned,
            "game_taught": t_cover}
    out = {}
    for name in METHODS:
        t = time.perf_counter()
        out[name] = made[name]()
        rec["time_s"][name] = time.perf_counter() - t + base[name]
        rec["scores"][name] = case_scores(out[name], case)
    rec["changed"] = {name: not same_modes(out[name], learned)
                      for name in ("game_rescored", "game_pooled", "game_pairs")}
    rec["spread_m"] = spread(learned, case.scored)
    return rec


def same_modes(a: np.ndarray, b: np.ndarray) -> bool:
    """Whether two sets of joint modes ``[J, N, T, 2]`` hold the same modes, in any
    order."""
    return a.shape == b.shape and all(any(np.array_equal(x, y) for y in b) for x in a)


def spread(modes: np.ndarray, scored: np.ndarray) -> float:
    """The mean over pairs of joint modes ``modes [J, N, T, 2]`` of their mean final
    distance over the ``scored`` agents (m)."""
    from data.joint_select import modes_distance
    j = len(modes)
    return float(modes_distance(modes, scored).sum() / max(j * (j - 1), 1))


def summary(records: list[dict]) -> dict:
    """The ``--json`` document's methods, differences and times (module docstring)."""
    from data.multi_agent_metrics import METRICS

    from ..experiments.common import mean_ci
    methods = {m: {k: mean_ci([r["scores"][m][k] for r in records]) for k in METRICS}
               for m in METHODS}
    diffs = {f"{a}_minus_{b}": {k: {key: v for key, v in mean_ci(
        [r["scores"][a][k] - r["scores"][b][k] for r in records]).items() if key != "n"}
        for k in METRICS} for a, b in COMPARED}
    times = {m: float(np.mean([r["time_s"][m] + r["marginals_s"] for r in records]))
             for m in METHODS}
    changed = {m: int(sum(r["changed"][m] for r in records)) for m in records[0]["changed"]}
    return {"methods": methods, "differences": diffs, "time_per_case_s": times,
            "changed_cases": changed, "where": breakdown(records)}


GROUPS = {"cover_collides": lambda r: r["scores"]["cover_only"]["cross_collision_rate"] > 0,
          "cover_clean": lambda r: r["scores"]["cover_only"]["cross_collision_rate"] == 0,
          "slow": lambda r: r["speed"] < SLOW_MPS, "moving": lambda r: r["speed"] >= SLOW_MPS,
          "pairs_changed": lambda r: r["changed"]["game_pairs"],
          "modes_close": lambda r: r["spread_m"] < SPREAD_M,
          "modes_apart": lambda r: r["spread_m"] >= SPREAD_M}
SLOW_MPS = 3.0  # the scored agents' mean present speed: queues and yields below it
SPREAD_M = 1.0  # the learned modes' mean pairwise final distance: the track's lateral
#                 miss threshold (modes closer than it differ by less than a miss)


def breakdown(records: list[dict]) -> dict:
    """Where the game adds and where it costs: per group of cases (:data:`GROUPS`: the
    cover's modes colliding or not, the agents slow or moving at the present, the pair
    game changing the learned modes, the learned modes close or apart) the games' paired
    differences in minJointFDE and consistent minJointMR, and the group's size."""
    from ..experiments.common import mean_ci
    out = {}
    for g, keep in GROUPS.items():
        rows = [r for r in records if keep(r)]
        out[g] = {"cases": len(rows)} | {f"{a}_minus_{b}": {k: mean_ci(
            [r["scores"][a][k] - r["scores"][b][k] for r in rows])
            for k in ("minJointFDE", "consistent_minJointMR")} for a, b in GAMES}
    return out


def heads_used(args) -> dict:
    """The joint heads behind ``learned`` and ``game_taught`` (file names), and the
    marginal ensemble under every method (its path as given; the shipped one by name)."""
    from pathlib import Path

    from ..wiring.adapters import DEFAULT_CHECKPOINT
    from ..wiring.multi_agent import head_paths
    return {"learned": [Path(p).name for p in head_paths(args.joint_checkpoint)],
            "game_taught": [Path(p).name for p in head_paths(args.game_checkpoint, "game")],
            "ensemble": str(args.checkpoint or DEFAULT_CHECKPOINT.name)}


def cmd_multi_agent(args) -> int:
    from tqdm import tqdm

    from data.dataset import Dataset
    from models.features import frame_index
    files = Dataset.open(args.data_root).chosen_files(args.scenario, args.files) \
        if args.files else None
    cases = select_cases(args.data_root, args.scenario, args.split, args.cases, files)
    t0, records, index = time.perf_counter(), [], {}
    for i, (fd, case) in enumerate(tqdm(cases, desc="cases", unit="case", disable=None,
                                        file=sys.stderr)):
        ix = index.setdefault(case.file, frame_index(fd.tracks))
        rng = np.random.default_rng([args.seed, case.file, case.frame])
        records.append(case_record(fd, case, ix, args, rng))
    doc = {"protocol": "multi-agent", "scenario": args.scenario,
           "split": args.split if files is None else None, "files": files,
           "cases": len(records), "agents_per_case": float(np.mean([r["agents"] for r in records])),
           "truth_cross_collision_rate": float(np.mean([r["truth_collides"] for r in records])),
           **summary(records), "seed": args.seed, "heads": heads_used(args),
           "wall_time_s": round(time.perf_counter() - t0, 2)}
    if args.per_case:
        doc["per_case"] = [{"case": r["case"], "scores": r["scores"]} for r in records]
    if args.json:
        print(json.dumps(doc))
        return 0
    where = args.split if files is None else f"files {args.files}"
    print(f"{doc['cases']} cases of {args.scenario} ({where}), "
          f"{doc['agents_per_case']:.1f} agents a case")
    for m, by in doc["methods"].items():
        print(f"  {m:>12}: " + "  ".join(f"{k} {v['mean']:.3f} ± {v['ci95']:.3f}"
                                         for k, v in by.items())
              + f"  ({1000 * doc['time_per_case_s'][m]:.0f} ms a case)")
    for d, by in doc["differences"].items():
        print(f"  {d}: " + "  ".join(f"{k} {v['mean']:+.3f} ± {v['ci95']:.3f}"
                                     for k, v in by.items()))
    return 0
