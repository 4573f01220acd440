"""``phmcts experiment search``: planning reward versus iterations, and the search's shape.

For every selected pair, seed, method and iteration budget one plan is made from a fresh
tree (gammas from ``--gamma-ego``/``--gamma-opponent``, default 0.5 each; the planner's
default parameters, the same for every method). The noisy-GT heuristic of a (pair,
seed) is drawn from ``Generator([seed, pair index])``, so every method and budget sees
the same prediction. Reported: the ego
reward of the returned joint plan (mean and 95% interval over pairs x seeds) per budget
(paper Fig. rewards) and, at the largest budget, per layer the visits of the chosen node
(V_Max) and of its most visited sibling (V_Other), the maximum depth and the wall time
per plan (paper Table II). Layers a plan did not reach count as 0 visits.
"""

from __future__ import annotations

import json
import sys
from functools import lru_cache
from pathlib import Path

import numpy as np

from data.contest import ContestConfig
from data.errors import DataError
from data.plotting import save
from planner.config import PlannerConfig

from .. import planning
from .closed_loop import contested_pairs
from .common import (
    check_gamma,
    mean_ci,
    pair_settings,
    parse_iterations,
    scene_for,
    select_pairs,
)

HELP = "reward vs iterations, depth and visits per layer"
QUICK_HELP = "4 pairs, 2 seeds, 3 budgets"
DEFAULT_PAIRS = 20
TIMING_KEYS = ("wall_time_s",)
DEFAULT_METHODS = ("ph-mcts/noisy-gt", "ph-mcts/learned", "mcts", "ibr")
DEFAULT_ITERATIONS = (100, 300, 1000, 3000, 10000, 30000)
QUICK_ITERATIONS = (100, 1000, 3000)


def parse_method(spec: str) -> tuple[str, str, str]:
    """``method[/heuristic[/range space]]`` -> (method, heuristic, space)."""
    parts = spec.split("/")
    method = parts[0]
    heuristic = parts[1] if len(parts) > 1 else "none"
    space = parts[2] if len(parts) > 2 else "sv"
    return method, heuristic, space


@lru_cache(maxsize=64)
def _coupling(pair: str, data_root: str) -> dict:
    """The pair's :func:`phmcts.planning.scene_coupling` (once per pair and process)."""
    _, scene = scene_for({"pair": json.loads(pair), "data_root": data_root})
    return planning.scene_coupling(scene, PlannerConfig()).to_json()


def run_job(job: dict) -> dict:
    import torch
    torch.set_num_threads(1)
    fd, scene = scene_for(job)
    method, heuristic, space = parse_method(job["method"])
    cfg, gammas = PlannerConfig(range_space=space), tuple(job.get("gammas", (0.5, 0.5)))
    res, _, _ = planning.plan_scene(
        fd, scene, cfg, method, heuristic, job["iterations"],
        job["seed"], np.random.default_rng([job["seed"], job["pair_index"]]),
        gammas, job.get("checkpoint"), job.get("noise_m", planning.NOISE_M))
    value = planning.game_value(res, scene, cfg, gammas).to_json()
    coupled = _coupling(json.dumps(job["pair"], sort_keys=True), job["data_root"])
    return {k: job[k] for k in ("pair_index", "seed", "method", "iterations")} | value | {
        "interaction_gain": coupled["interaction_gain"],
        "ego_reward": res.ego_reward, "opponent_reward": res.opponent_reward,
        "safe": res.safe, "max_depth": res.max_depth, "nodes": res.nodes,
        "visits_by_layer": res.visits_by_layer, "wall_time_s": res.wall_time_s,
        "iterations_used": res.iterations}


def add_args(p, positive_int) -> None:
    p.add_argument("--methods", default=",".join(DEFAULT_METHODS),
                   help="comma list of method[/heuristic[/sv|xy]]")
    p.add_argument("--iterations", default=",".join(map(str, DEFAULT_ITERATIONS)))
    p.add_argument("--gamma-ego", type=float, default=0.5)
    p.add_argument("--gamma-opponent", type=float, default=0.5)
    p.add_argument("--starts", choices=("mined", "contested"), default="mined",
                   help="the mined frames, or each pair's contested start (as closed-loop)")
    p.add_argument("--max-gap", type=float, default=ContestConfig.max_gap_s, metavar="S",
                   help="with --starts contested: free-drive arrival gap at most S")


def parse_methods(text: str) -> list[str]:
    out = []
    for spec in (t.strip() for t in text.split(",") if t.strip()):
        method, heuristic, space = parse_method(spec)
        if method not in ("ph-mcts", "mcts", "ibr") or heuristic not in (
                "noisy-gt", "learned", "none") or space not in ("sv", "xy"):
            raise DataError(f"bad method {spec!r}: expected method[/heuristic[/sv|xy]]")
        out.append(spec)
    if not out:
        raise DataError("--methods is empty")
    return out


def build(args) -> tuple[dict, list[dict]]:
    methods, its = parse_methods(args.methods), parse_iterations(args.iterations)
    gammas = (check_gamma(args.gamma_ego), check_gamma(args.gamma_opponent))
    if args.quick:
        args.pairs, args.seeds, its = min(args.pairs, 4), min(args.seeds, 2), \
            list(QUICK_ITERATIONS)
    if args.starts == "contested":
        if not args.max_gap > 0:
            raise DataError("--max-gap must be > 0")
        pairs = contested_pairs(args)
    else:
        pairs = select_pairs(args.data_root, args.scenario, args.split, args.pairs)
    settings = pair_settings(args, args.pairs, pairs) | {
        "methods": methods, "iterations": its, "gamma_ego": gammas[0],
        "gamma_opponent": gammas[1], "starts": args.starts}
    return settings, make_jobs(pairs, args.seeds, methods, its, args.data_root,
                               args.checkpoint, gammas)


def make_jobs(pairs: list[dict], seeds: int, methods, iterations, data_root: str,
              checkpoint: str | None, gammas=(0.5, 0.5)) -> list[dict]:
    return [{"pair": p, "pair_index": i, "seed": s, "method": m, "iterations": n,
             "data_root": data_root, "checkpoint": checkpoint, "gammas": list(gammas)}
            for i, p in enumerate(pairs) for s in range(seeds) for m in methods
            for n in iterations]


def aggregate(records: list[dict], settings: dict) -> dict:
    s = summarise(records, settings["methods"], settings["iterations"])
    gains = {r["pair_index"]: r["interaction_gain"] for r in records}
    paired = paired_differences(records, settings["methods"], settings["iterations"])
    return s | {"interaction_gain_by_pair": {str(i): gains[i] for i in sorted(gains)},
                "coupled_pairs": sum(g is not None and g > 0 for g in gains.values()),
                "paired_differences": paired,
                "iterations_to_99": iterations_to(records, settings["methods"],
                                                  settings["iterations"]),
                "value_vs_iterations": curves(  # the plan's value in the game
                    records, settings["methods"], settings["iterations"],
                    "ego_value_vs_best_response")}


PAIRED = (("ph-mcts/learned", "mcts"), ("ph-mcts/noisy-gt", "mcts"),
          ("ph-mcts/learned", "ibr"), ("ph-mcts/noisy-gt", "ibr"), ("mcts", "ibr"))


def _values(records: list[dict]) -> dict:
    """``{(method, budget, pair, seed): value against the best response}``."""
    return {(r["method"], r["iterations"], r["pair_index"], r["seed"]):
            r["ego_value_vs_best_response"] for r in records}


def paired_differences(records: list[dict], methods, iterations) -> dict:
    """``{"a - b": {budget: mean_ci}}``: the value against the best response of method
    ``a`` minus that of ``b`` on the same pair and seed, for the pairs of :data:`PAIRED`
    that were run."""
    value = _values(records)
    out = {}
    for a, b in PAIRED:
        if a in methods and b in methods:
            out[f"{a} - {b}"] = {
                str(n): mean_ci([v - value[(b, n, p, s)] for (m, k, p, s), v in value.items()
                                 if m == a and k == n and (b, n, p, s) in value])
                for n in iterations}
    return out


def iterations_to(records: list[dict], methods, iterations, share: float = 0.99) -> dict:
    """Per method, over its pair x seed runs: the smallest budget whose value against the
    best response reaches ``share`` of the run's value at the largest budget (the
    paper's "converges faster"; each budget is its own search with the same seed, so
    this reads the anytime curve at the budgets run): ``{"median", "by_budget":
    {budget: share of runs reaching it by then}, "n"}``."""
    top = max(iterations)
    value = _values(records)
    out = {}
    for m in methods:
        runs = sorted({(p, s) for (mm, n, p, s) in value if mm == m and n == top})
        first = []
        for p, s in runs:
            goal = share * value[(m, top, p, s)]
            first.append(next(n for n in sorted(iterations)
                              if (m, n, p, s) in value and value[(m, n, p, s)] >= goal))
        if first:
            out[m] = {"median": float(np.median(first)), "n": len(first),
                      "by_budget": {str(n): float(np.mean([f <= n for f in first]))
                                    for n in sorted(iterations)}}
    return out


def wall_ms(records: list[dict], timings: list[dict], method: str, iterations: int) -> dict:
    """Mean wall time per plan of ``method`` at ``iterations``, from ``run.json``."""
    wall = {t["job_index"]: t["wall_time_s"] for t in timings}
    return mean_ci([1000 * wall[r["job_index"]] for r in records
                    if r["method"] == method and r["iterations"] == iterations
                    and r["job_index"] in wall])


def curves(records: list[dict], methods, iterations, key: str) -> dict:
    """``{method: {budget: mean_ci of the records' key}}``."""
    return {m: {str(n): mean_ci([r[key] for r in records
                                 if r["method"] == m and r["iterations"] == n])
                for n in iterations} for m in methods}


def summarise(records: list[dict], methods, iterations, horizon: int = 5) -> dict:
    top = max(iterations)
    table = {}
    for m in methods:
        rows = [r for r in records if r["method"] == m]
        final = [r for r in rows if r["iterations"] == top]
        if not final:
            continue
        vis = np.zeros((len(final), 2 * horizon, 2))
        for k, r in enumerate(final):
            for layer, (a, b) in enumerate(r["visits_by_layer"][:2 * horizon]):
                vis[k, layer] = a, b
        table[m] = {"v_max": vis[:, :, 0].mean(0).round(1).tolist(),
                    "v_other": vis[:, :, 1].mean(0).round(1).tolist(),
                    "max_depth": mean_ci([r["max_depth"] for r in final]),
                    "ego_reward": mean_ci([r["ego_reward"] for r in final]),
                    "safe_share": float(np.mean([r["safe"] for r in final]))}
    return {"reward_vs_iterations": curves(records, methods, iterations, "ego_reward"),
            "at_max_iterations": table,
            "max_iterations": top}


def plot_rewards(summary: dict, iterations, ax=None):
    from data.plotting import new_axes
    ax = new_axes(ax, (7, 4.5))
    for m, curve in summary["reward_vs_iterations"].items():
        xs = [n for n in iterations if curve[str(n)]["n"]]
        mu = np.array([curve[str(n)]["mean"] for n in xs])
        ci = np.array([curve[str(n)]["ci95"] for n in xs])
        ax.plot(xs, mu, "-o", label=m)
        ax.fill_between(xs, mu - ci, mu + ci, alpha=0.2)
    ax.set_xscale("log")
    ax.set_xlabel("maximum iterations")
    ax.set_ylabel("ego reward of the returned plan")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return ax


def reward_table(summary: dict, iterations, first: str,
                 key: str = "reward_vs_iterations",
                 title: str = "Ego reward of the returned plan") -> list[str]:
    """Markdown rows: the curve ``summary[key]`` (mean ± 95% interval) per method and
    budget."""
    lines = [f"## {title} (mean ± 95% interval)", "",
             f"| {first} | " + " | ".join(str(n) for n in iterations) + " |",
             "| --- |" + " --- |" * len(iterations)]
    for m, curve in summary[key].items():
        cells = [f"{c['mean']:.3f} ± {c['ci95']:.3f}" if c["n"] else "–"
                 for c in (curve[str(n)] for n in iterations)]
        lines.append(f"| {m} | " + " | ".join(cells) + " |")
    return lines


def _convergence_lines(s: dict, iterations) -> list[str]:
    lines = [f"## Runs within 1% of their own {s['max_iterations']}-iteration value, by "
             "budget", "", "| method | median budget | "
             + " | ".join(str(n) for n in iterations) + " |",
             "| --- | --- |" + " --- |" * len(iterations)]
    for m, c in s["iterations_to_99"].items():
        lines.append(f"| {m} | {c['median']:.0f} | "
                     + " | ".join(f"{c['by_budget'][str(n)]:.2f}" for n in iterations) + " |")
    return lines


def _coupling_line(s: dict) -> str:
    g = s["interaction_gain_by_pair"]
    coupled = [i for i, v in g.items() if v is not None and v > 0]
    return (f"Pairs holding a game (interaction gain > 0: the solo optima are not safe "
            f"together, `planner.coupling`): {s['coupled_pairs']} of {len(g)}"
            + (f" (pairs {', '.join(coupled)})." if coupled else "."))


def report(doc: dict, timings: list[dict], out: Path) -> str:
    s = doc["summary"]
    its = doc["settings"]["iterations"]
    save(plot_rewards(s, its), out / "rewards.png")
    lines = ["# Search experiment", "", f"Command: `{doc['command']}`", "",
             f"{doc['settings']['n_pairs']} pairs of {doc['settings']['scenario']} "
             f"({doc['settings']['split']} files) x {doc['settings']['seeds']} seeds; gamma "
             f"ego {doc['settings']['gamma_ego']}, opponent {doc['settings']['gamma_opponent']}; "
             f"{doc['settings'].get('starts', 'mined')} starts.",
             "", *reward_table(s, its, "method"), "", "![rewards](rewards.png)", "",
             _coupling_line(s), "",
             *reward_table(s, its, "method", "value_vs_iterations",
                           "Ego value against the opponent's best response, the plan's "
                           "value in the Stackelberg game"), "",
             *reward_table(s, its, "difference", "paired_differences",
                           "Paired differences of that value (same pair and seed)"), "",
             *_convergence_lines(s, its), "",
             f"## At {s['max_iterations']} iterations (paper Table II)", "",
             "| method | max depth | ego reward | safe | ms / plan | V_Max by layer | "
             "V_Other by layer |", "| --- | --- | --- | --- | --- | --- | --- |"]
    for m, t in s["at_max_iterations"].items():
        ms = wall_ms(doc["records"], timings, m, s["max_iterations"])["mean"]
        lines.append(
            f"| {m} | {t['max_depth']['mean']:.2f} ± {t['max_depth']['ci95']:.2f} | "
            f"{t['ego_reward']['mean']:.3f} ± {t['ego_reward']['ci95']:.3f} | "
            f"{t['safe_share']:.2f} | {'–' if ms is None else f'{ms:.1f}'} | "
            f"{' / '.join(f'{v:.0f}' for v in t['v_max'])} | "
            f"{' / '.join(f'{v:.0f}' for v in t['v_other'])} |")
    text = "\n".join(lines) + "\n"
    (out / "report.md").write_text(text)
    print(text, file=sys.stderr)
    return text
