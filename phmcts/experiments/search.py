"""``phmcts experiment search``: a plan's value in the game versus iterations, and the
search's shape.

For every selected pair, seed, method and iteration budget one plan is made from a fresh
tree (gammas from ``--gamma-ego``/``--gamma-opponent``, default 0.5 each; the planner's
default parameters, the same for every method; starts: the mined frames or, with
``--starts contested``, the closed loop's contested starts). The noisy-GT heuristic of a
(pair, seed) is drawn from ``Generator([seed, pair index])``, so every method and budget
sees the same prediction. Methods: PH-MCTS with either heuristic, general MCTS, IBR
capped at the budget and IBR run to convergence (``ibr-converged``: the budget is per
best-response search, its total beside it; see :mod:`planner.search.plan`).

Each plan is valued against the opponent's exact best response (the plan's value in the
Stackelberg game) and, as the old score, against its own opponent actions. Reported
(:mod:`.search_stats`): per budget the value's mean and 95% interval and paired
differences on the same pair and seed; the paper's claims with intervals and verdicts;
Table II at the largest budget (V_Max and V_Other per layer, the ratio of V_Max with a
bootstrap interval, max depth, iterations used, wall time); the budget reaching 99% of
each run's own top value; the pairs holding a game (``interaction_gain`` > 0) and the
value tables on them and on the rest (pairs with no safe joint plan count with the
rest). Layers a plan did not reach count as 0 visits.
"""

from __future__ import annotations

import json
from functools import lru_cache
from pathlib import Path

import numpy as np

from data.errors import DataError
from data.outputs import write_text
from data.plotting import save
from planner.game.config import HEURISTICS, METHODS, RANGE_SPACES

from ..wiring import planning
from ..wiring.loops import add_contest_args, contested_pairs
from ..wiring.pairs import scene_for, select_pairs
from .common import check_gamma, pair_settings, parse_iterations
from .search_stats import (by_game, claims, curves, iterations_to, paired_differences,
    summarise, vmax_ratio, wall_ms)

HELP = "reward vs iterations, depth and visits per layer"
QUICK_HELP = "4 pairs, 2 seeds, 3 budgets"
DEFAULT_PAIRS = 20
TIMING_KEYS = ("wall_time_s",)
DEFAULT_METHODS = ("ph-mcts/noisy-gt", "ph-mcts/learned", "mcts", "ibr", "ibr-converged")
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
    """The pair's :func:`phmcts.wiring.planning.scene_coupling` (once per pair and process)."""
    _, scene = scene_for({"pair": json.loads(pair), "data_root": data_root})
    cfg = planning.planner_config((scene.ego, scene.opponent))
    return planning.scene_coupling(scene, cfg).to_json()


def run_job(job: dict) -> dict:
    import torch
    torch.set_num_threads(1)
    fd, scene = scene_for(job)
    method, heuristic, space = parse_method(job["method"])
    cfg = planning.planner_config((scene.ego, scene.opponent), range_space=space)
    gammas = tuple(job.get("gammas", (0.5, 0.5)))
    obstacles = planning.traffic_obstacles(job.get("traffic", "none"), fd, scene,
                                           checkpoint=job.get("checkpoint"))
    res, _, _ = planning.plan_scene(
        fd, scene, cfg, method, heuristic, job["iterations"],
        job["seed"], np.random.default_rng([job["seed"], job["pair_index"]]),
        gammas=gammas, checkpoint=job.get("checkpoint"),
        noise_m=job.get("noise_m", planning.NOISE_M), obstacles=obstacles)
    value = planning.game_value(res, scene, cfg, gammas, obstacles).to_json()
    coupled = _coupling(json.dumps(job["pair"], sort_keys=True), job["data_root"])
    return {k: job[k] for k in ("pair_index", "seed", "method", "iterations")} | value | {
        "interaction_gain": coupled["interaction_gain"],
        "ego_reward": res.ego_reward, "opponent_reward": res.opponent_reward,
        "safe": res.safe, "max_depth": res.max_depth, "nodes": res.nodes,
        "visits_by_layer": res.visits_by_layer, "wall_time_s": res.wall_time_s,
        "iterations_used": res.iterations, "rounds": res.rounds, "converged": res.converged,
        "traffic": res.traffic, "traffic_near": res.traffic_near}


def add_args(p, positive_int) -> None:
    p.add_argument("--methods", default=",".join(DEFAULT_METHODS),
                   help="comma list of method[/heuristic[/sv|xy]]")
    p.add_argument("--iterations", default=",".join(map(str, DEFAULT_ITERATIONS)))
    p.add_argument("--gamma-ego", type=float, default=0.5)
    p.add_argument("--gamma-opponent", type=float, default=0.5)
    p.add_argument("--starts", choices=("mined", "contested"), default="mined",
                   help="the mined frames, or each pair's contested start (as closed-loop)")
    add_contest_args(p, "with --starts contested")


def parse_methods(text: str) -> list[str]:
    out = []
    for spec in (t.strip() for t in text.split(",") if t.strip()):
        method, heuristic, space = parse_method(spec)
        if method not in METHODS or heuristic not in HEURISTICS or space not in RANGE_SPACES:
            raise DataError(f"bad method {spec!r}: expected method[/heuristic[/sv|xy]]")
        if spec in out:
            raise DataError(f"--methods names {spec!r} twice (every job would run twice)")
        out.append(spec)
    if not out:
        raise DataError("--methods is empty")
    return out


def build(args) -> tuple[dict, list[dict]]:
    methods, its = parse_methods(args.methods), parse_iterations(args.iterations)
    gammas = (check_gamma(args.gamma_ego), check_gamma(args.gamma_opponent))
    if args.quick:
        if args.iterations != ",".join(map(str, DEFAULT_ITERATIONS)):
            raise DataError("--quick sets the budgets (100, 1000, 3000): give --iterations "
                            "or --quick, not both")
        args.pairs, args.seeds, its = min(args.pairs, 4), min(args.seeds, 2), \
            list(QUICK_ITERATIONS)
    if args.starts == "contested":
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
    methods, its = settings["methods"], settings["iterations"]
    s = summarise(records, methods, its)
    gains = {r["pair_index"]: r["interaction_gain"] for r in records}
    ratios = {f"{a} / mcts": vmax_ratio(records, a, "mcts", max(its))
              for a in ("ph-mcts/learned", "ph-mcts/noisy-gt") if a in methods
              and "mcts" in methods}
    return s | {"interaction_gain_by_pair": {str(i): gains[i] for i in sorted(gains)},
                "coupled_pairs": sum(g is not None and g > 0 for g in gains.values()),
                "paired_differences": paired_differences(records, methods, its),
                "iterations_to_99": iterations_to(records, methods, its),
                "value_vs_iterations": curves(  # the plan's value in the game
                    records, methods, its, "ego_value_vs_best_response"),
                "v_max_ratio": ratios, "claims": claims(records, methods, its),
                "by_game": by_game(records, methods, its)}


def plot_rewards(summary: dict, iterations, ax=None, key: str = "reward_vs_iterations",
                 label: str = "ego reward of the returned plan"):
    """Mean and 95% band of ``summary[key]`` per method against the budget."""
    from data.plotting import new_axes
    ax = new_axes(ax, (7, 4.5))
    for m, curve in summary[key].items():
        xs = [n for n in iterations if curve[str(n)]["n"]]
        mu = np.array([curve[str(n)]["mean"] for n in xs])
        ci = np.array([curve[str(n)]["ci95"] for n in xs])
        ax.plot(xs, mu, "-o", label=m)
        ax.fill_between(xs, mu - ci, mu + ci, alpha=0.2)
    ax.set_xscale("log")
    ax.set_xlabel("maximum iterations (ibr-converged: per best-response search)")
    ax.set_ylabel(label)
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
            f"together, `planner.game.coupling`): {s['coupled_pairs']} of {len(g)}"
            + (f" (pairs {', '.join(coupled)})." if coupled else "."))


def _claim_lines(s: dict, top: int, which: str = "") -> list[str]:
    lines = [f"## The paper's claims at {top} iterations{which} (paired on the same pair "
             "and seed; mean ± 95% interval over the pairs, each pair's seeds averaged)",
             "", "| claim | difference | mean ± 95% | pairs (runs) | verdict |",
             "| --- | --- | --- | --- | --- |"]
    for c in s["claims"]:
        what = ("log10 budget to 99%: " if c["claim"] == "faster convergence" else "") + (
            f"{c['b']} - {c['a']}" if c["claim"] == "faster convergence"
            else f"{c['a']} - {c['b']}")
        cell = "–" if not c["n"] else f"{c['mean']:+.3f} ± {c['ci95']:.3f}"
        lines.append(f"| {c['claim']} | {what} | {cell} | {c['n']} ({c['runs']}) | "
                     f"{c['verdict']} |")
    return lines


def _ratio_lines(s: dict) -> list[str]:
    lines = ["## Ratio of V_Max between methods by layer (paper Table II's last row; "
             "95% bootstrap interval over the pairs)", ""]
    for name, rows in s["v_max_ratio"].items():
        cells = ["–" if r["ratio"] is None else f"{r['ratio']:.2f} [{r['lo']:.2f}, {r['hi']:.2f}]"
                 for r in rows]
        lines += [f"| {name} | " + " | ".join(f"layer {k + 1}" for k in range(len(rows)))
                  + " |", "| --- |" + " --- |" * len(rows), "| ratio | " + " | ".join(cells)
                  + " |", ""]
    return lines


def _game_lines(s: dict, its) -> list[str]:
    lines = []
    for name, part in s["by_game"].items():
        title = "holding a game" if name == "game" else "holding no game"
        if not part["pairs"]:
            lines += [f"No pair {title}.", ""]
            continue
        lines += [*_claim_lines(part, max(its), f", the {part['pairs']} pairs {title}"), "",
                  *reward_table(part, its, "method", "value_vs_iterations",
                                f"Value against the best response, the {part['pairs']} "
                                f"pairs {title}"), "",
                  *reward_table(part, its, "difference", "paired_differences",
                                f"Paired differences, the {part['pairs']} pairs {title}"), ""]
    return lines


def _table2_lines(doc: dict, timings: list[dict], s: dict) -> list[str]:
    lines = [f"## At {s['max_iterations']} iterations (paper Table II)", "",
             "| method | max depth | ego reward | safe | iterations used | IBR rounds "
             "(converged) | ms / plan | V_Max by layer | V_Other by layer |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for m, t in s["at_max_iterations"].items():
        ms = wall_ms(doc["records"], timings, m, s["max_iterations"])["mean"]
        rounds = ("–" if t["converged_share"] is None else
                  f"{t['rounds']['mean']:.1f} ({t['converged_share']:.2f})")
        lines.append(
            f"| {m} | {t['max_depth']['mean']:.2f} ± {t['max_depth']['ci95']:.2f} | "
            f"{t['ego_reward']['mean']:.3f} ± {t['ego_reward']['ci95']:.3f} | "
            f"{t['safe_share']:.2f} | {t['iterations_used']['mean']:.0f} | {rounds} | "
            f"{'–' if ms is None else f'{ms:.1f}'} | "
            f"{' / '.join(f'{v:.0f}' for v in t['v_max'])} | "
            f"{' / '.join(f'{v:.0f}' for v in t['v_other'])} |")
    return lines


def report(doc: dict, timings: list[dict], out: Path) -> str:
    s = doc["summary"]
    its = doc["settings"]["iterations"]
    save(plot_rewards(s, its), out / "rewards.png")
    save(plot_rewards(s, its, key="value_vs_iterations",
                      label="ego value against the best response"), out / "values.png")
    st = doc["settings"]
    lines = ["# Search experiment", "", f"Command: `{doc['command']}`", "",
             f"{st['n_pairs']} pairs of {st['scenario']} ({st['split']} files) x "
             f"{st['seeds']} seeds; gamma ego {st['gamma_ego']}, opponent "
             f"{st['gamma_opponent']}; {st.get('starts', 'mined')} starts.", "",
             _coupling_line(s), "",
             *reward_table(s, its, "method", "value_vs_iterations",
                           "Ego value against the opponent's best response, the plan's "
                           "value in the Stackelberg game"), "", "![values](values.png)", "",
             *reward_table(s, its, "difference", "paired_differences",
                           "Paired differences of that value (same pair and seed)"), "",
             *_claim_lines(s, s["max_iterations"]), "", *_ratio_lines(s), *_game_lines(s, its),
             *_convergence_lines(s, its), "", *_table2_lines(doc, timings, s), "",
             *reward_table(s, its, "method", title="Ego reward against the plan's own "
                           "opponent actions (the old score)"), "",
             "![rewards](rewards.png)"]
    text = "\n".join(lines) + "\n"
    write_text(out / "report.md", text)
    return text
