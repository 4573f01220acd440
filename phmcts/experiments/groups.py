"""``phmcts experiment groups``: what the prediction heuristic buys as M grows.

Real groups of three (:mod:`data.groups`), taken round-robin over the split's files;
each planned at M = 3 (the whole group) and M = 2 (its first two members, the third then
checked as traffic), by each method (default PH-MCTS with the learned heuristic on every
predicted member, and general MCTS), for every seed, at one budget (gammas 0.5).

Reported per (method, M): the tree's depth (and as a share of the M N layers), the
chosen node's visits V_Max per layer, iterations/s of the search alone, and the ego's
value against best-responding followers (:func:`planner.values.group_value.follower_value`:
exact at M = 2, the followers' iterated best response at M = 3). Paired over
(group, seed): PH-MCTS minus MCTS in depth and value at each M. *Tamed* is read off
the depth: general MCTS at a fixed budget reaches about ``log_b(iterations)`` layers
for a branching ``b``, the same at M = 2 and 3, i.e. a share of the horizon that falls
as ``1/M``; a heuristic tames the exponential cost where its share of the layers
falls less.
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import numpy as np

from data.dataset import Dataset
from data.errors import DataError
from data.groups import Group
from data.outputs import write_text
from data.plotting import new_axes, save
from data.scene import build_group_scene
from planner.game.config import GROUP_METHODS

from ..wiring import sources
from ..wiring.vocabulary import GUIDING, budget
from ..wiring.pairs import file_data, round_robin
from .common import ci_text as _ci, mean_ci

HELP = "PH-MCTS against general MCTS on real groups of three, at M = 2 and 3"
QUICK_HELP = "3 groups, 1 seed, 3,000 iterations"
DEFAULT_PAIRS = 20
TIMING_KEYS = ("wall_time_s", "iterations_per_s")
METHODS = ("ph-mcts/learned", "mcts")


def add_args(p, positive_int) -> None:
    p.add_argument("--methods", default=",".join(METHODS),
                   help="comma list of method[/heuristic] (ph-mcts, mcts, ibr)")
    p.add_argument("--agents", default="2,3", help="comma list of M (2, 3)")
    p.add_argument("--iterations", type=budget, default=30000)


def _parse(args) -> tuple[list[str], list[int]]:
    methods = [t.strip() for t in args.methods.split(",") if t.strip()]
    for m in methods:
        name, _, h = m.partition("/")
        if name not in GROUP_METHODS or h not in ("", *GUIDING):
            raise DataError(f"bad method {m!r} in --methods")
    try:
        ms = sorted({int(t) for t in args.agents.split(",") if t.strip()})
    except ValueError:
        raise DataError(f"bad --agents {args.agents!r}") from None
    if not methods or not ms or any(m not in (2, 3) for m in ms):
        raise DataError("--methods needs a method and --agents values of 2 or 3")
    return methods, ms


def select_groups(data_root: str, scenario: str, split: str, n: int) -> list[dict]:
    """``n`` groups round-robin over the split's files, as JSON (scenario added)."""
    ds = Dataset.open(data_root)
    from ..wiring.group_planning import groups_of
    per_file = [groups_of(file_data(data_root, scenario, f))
                for f in ds.split_files(scenario, split)]
    chosen = round_robin(per_file, n)
    if len(chosen) < n:
        raise DataError(f"only {len(chosen)} groups of three in the {split} split of "
                        f"{scenario} ({n} asked for)")
    return [g.to_json() | {"scenario": scenario} for g in chosen[:n]]


def build(args) -> tuple[dict, list[dict]]:
    methods, ms = _parse(args)
    n, seeds, its = args.pairs, args.seeds, args.iterations
    if args.quick:
        n, seeds, its = min(n, 3), 1, min(its, 3000)
    groups = select_groups(args.data_root, args.scenario, args.split, n)
    settings = {"scenario": args.scenario, "split": args.split, "n_groups": n,
                "seeds": seeds, "methods": methods, "agents": ms, "iterations": its,
                "groups": [{k: g[k] for k in ("file", "agent_ids", "frame")} for g in groups]}
    jobs = [{"group": g, "group_index": i, "seed": s, "method": m, "agents": k,
             "iterations": its, "data_root": args.data_root, "checkpoint": args.checkpoint}
            for i, g in enumerate(groups) for s in range(seeds) for k in ms for m in methods]
    return settings, jobs


@lru_cache(maxsize=16)
def _pairs(data_root: str, scenario: str, file: int):
    return sources.mined(file_data(data_root, scenario, file), sources.ORDER_OPEN_MINING)


def group_scene(job: dict):
    g = job["group"]
    fd = file_data(job["data_root"], g["scenario"], g["file"])
    group = Group(g["file"], tuple(g["agent_ids"]), g["frame"],
                  tuple(tuple(x) for x in g["links"]), g["shape"], g.get("case_id"))
    return fd, build_group_scene(fd.tracks, group, _pairs(job["data_root"], g["scenario"],
                                                          g["file"]), fd.road_map)


def run_job(job: dict) -> dict:
    import torch

    from planner.game.game import game_arrays
    from planner.search.plan import action_indices, plan
    from planner.values.group_value import follower_value

    from ..wiring import group_planning as gp, planning
    torch.set_num_threads(1)
    fd, gs = group_scene(job)
    m = job["agents"]
    cfg = planning.planner_config(gs.agents[:m])
    method, _, heuristic = job["method"].partition("/")
    heuristic = heuristic or "none"
    agents = gp.group_agents(gs, [0.5] * m, m)
    ranges = gp.group_ranges(heuristic, fd, gs, agents, cfg,
                             np.random.default_rng([job["seed"], job["group_index"]]),
                             job.get("checkpoint"))
    obstacles = gp.group_traffic(job.get("traffic", "none"), fd, gs, m, job.get("checkpoint"))
    t_root = gs.group.frame * gs.dt
    res = plan(agents, cfg, method, ranges, heuristic, job["iterations"], job["seed"],
               obstacles=obstacles, t_root=t_root)
    value = follower_value(game_arrays(agents, cfg, obstacles, t_root), cfg,
                           action_indices(cfg, res.actions))
    return {k: job[k] for k in ("group_index", "seed", "method", "agents")} | {
        "max_depth": res.max_depth, "layers": m * cfg.horizon, "nodes": res.nodes,
        "safe": res.safe, "visits_by_layer": res.visits_by_layer,
        "ego_value": value.ego_value, "value_converged": value.converged,
        "value_exact": value.exact, "wall_time_s": res.wall_time_s,
        "iterations_per_s": res.iterations / max(res.wall_time_s, 1e-9)}


def aggregate(records: list[dict], settings: dict) -> dict:
    cells = {}
    for meth in settings["methods"]:
        for m in settings["agents"]:
            rows = [r for r in records if r["method"] == meth and r["agents"] == m]
            if not rows:
                continue
            layers = max(len(r["visits_by_layer"]) for r in rows)
            vmax = [mean_ci([r["visits_by_layer"][d][0] if d < len(r["visits_by_layer"])
                             else 0 for r in rows]) for d in range(layers)]
            cells[f"{meth}@{m}"] = {
                "method": meth, "agents": m, "runs": len(rows),
                "depth": mean_ci([r["max_depth"] for r in rows]),
                "depth_share": mean_ci([r["max_depth"] / r["layers"] for r in rows]),
                "ego_value": mean_ci([r["ego_value"] for r in rows]),
                "safe": mean_ci([float(r["safe"]) for r in rows]),
                "value_converged": mean_ci([float(r["value_converged"]) for r in rows]),
                "vmax_by_layer": vmax}
    return {"cells": cells, "paired": _paired(records, settings)}


def _paired(records, settings) -> dict:
    """PH-MCTS minus MCTS per (group, seed) at each M: depth and ego value."""
    guided = [m for m in settings["methods"] if m.startswith("ph-mcts")]
    if not guided or "mcts" not in settings["methods"]:
        return {}
    key = {(r["method"], r["agents"], r["group_index"], r["seed"]): r for r in records}
    out = {}
    for m in settings["agents"]:
        pairs = [(key[(guided[0], m, g, s)], r) for (meth, mm, g, s), r in key.items()
                 if meth == "mcts" and mm == m and (guided[0], m, g, s) in key]
        out[str(m)] = {f: mean_ci([a[f] - b[f] for a, b in pairs])
                       for f in ("max_depth", "ego_value")}
    return out


def plot_depth(summary: dict, ax=None):
    ax = new_axes(ax, (6, 4))
    for meth in sorted({c["method"] for c in summary["cells"].values()}):
        cs = sorted((c for c in summary["cells"].values() if c["method"] == meth),
                    key=lambda c: c["agents"])
        ax.errorbar([c["agents"] for c in cs], [c["depth_share"]["mean"] for c in cs],
                    yerr=[c["depth_share"]["ci95"] for c in cs], marker="o", capsize=3,
                    label=meth)
    ax.set_xlabel("agents M")
    ax.set_ylabel("max depth / (M N) layers")
    ax.set_xticks(sorted({c["agents"] for c in summary["cells"].values()}))
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return ax


def report(doc: dict, timings: list[dict], out: Path) -> str:
    s, st = doc["summary"], doc["settings"]
    save(plot_depth(s), out / "depth.png")
    by_job = {r["job_index"]: r for r in doc["records"]}
    speed = {}
    for t in timings:
        r = by_job.get(t["job_index"])
        if r is not None:
            speed.setdefault(f"{r['method']}@{r['agents']}", []).append(t["iterations_per_s"])
    lines = ["# Groups of three: what the heuristic buys as M grows", "",
             f"Command: `{doc['command']}`", "",
             f"{st['n_groups']} groups of {st['scenario']} ({st['split']} files) x "
             f"{st['seeds']} seeds, {st['iterations']} iterations, gammas 0.5, traffic "
             f"`{st.get('traffic', 'none')}`. Mean ± 95% interval over runs.", "",
             "| method | M | runs | max depth | depth / (M N) | ego value vs best-responding "
             "followers | safe | followers' IBR settled | iterations/s |",
             "| --- |" + " --- |" * 8]
    for name, c in s["cells"].items():
        its = mean_ci(speed.get(name, []))
        lines.append(f"| {c['method']} | {c['agents']} | {c['runs']} | {_ci(c['depth'])} | "
                     f"{_ci(c['depth_share'])} | {_ci(c['ego_value'], '.3f')} | "
                     f"{_ci(c['safe'])} | {_ci(c['value_converged'])} | {_ci(its, '.0f')} |")
    if s["paired"]:
        lines += ["", "Paired (same group and seed), PH-MCTS minus MCTS:", "",
                  "| M | max depth | ego value |", "| --- | --- | --- |"]
        lines += [f"| {m} | {_ci(p['max_depth'])} | {_ci(p['ego_value'], '.3f')} |"
                  for m, p in s["paired"].items()]
    lines += ["", "V_Max (visits of the chosen node) by layer:", "",
              "| method | M | " + " | ".join(f"L{d + 1}" for d in range(15)) + " |",
              "| --- | --- |" + " --- |" * 15]
    for c in s["cells"].values():
        v = [f"{x['mean']:.0f}" if x["n"] else "–" for x in c["vmax_by_layer"]][:15]
        lines.append(f"| {c['method']} | {c['agents']} | " + " | ".join(
            v + ["–"] * (15 - len(v))) + " |")
    lines += ["", "![depth share](depth.png)"]
    text = "\n".join(lines) + "\n"
    write_text(out / "report.md", text)
    return text
