"""The search experiment's statistics: curves, paired differences, convergence budgets,
Table II, the pairs that hold a game, and the paper's claims with their intervals.

Every statistic reads the records of ``phmcts experiment search`` (one plan each: a
method, budget, pair and seed). *Paired* statistics compare two methods on the same pair
and seed, so the pair-to-pair spread of the scenes cancels. The value of a plan is
``ego_value_vs_best_response`` (the ego's reward when the opponent answers with its exact
best response: the plan's value in the Stackelberg game).
"""

from __future__ import annotations

import numpy as np

from .common import mean_ci

PAIRED = (("ph-mcts/learned", "mcts"), ("ph-mcts/noisy-gt", "mcts"),
          ("ph-mcts/learned", "ibr"), ("ph-mcts/noisy-gt", "ibr"), ("mcts", "ibr"),
          ("ph-mcts/learned", "ibr-converged"), ("ph-mcts/noisy-gt", "ibr-converged"),
          ("mcts", "ibr-converged"))
GUIDED = ("ph-mcts/learned", "ph-mcts/noisy-gt")
JOINT = ("ph-mcts/learned", "ph-mcts/noisy-gt", "mcts")
BOOTSTRAP = 1000


def _values(records: list[dict], key: str = "ego_value_vs_best_response") -> dict:
    """``{(method, budget, pair, seed): record[key]}``."""
    return {(r["method"], r["iterations"], r["pair_index"], r["seed"]): r[key]
            for r in records}


def _paired(value: dict, a: str, b: str, n: int) -> dict:
    """``{(pair, seed): value[a] - value[b]}`` at budget ``n`` over the runs both have."""
    return {(p, s): v - value[(b, n, p, s)] for (m, k, p, s), v in value.items()
            if m == a and k == n and (b, n, p, s) in value}


def paired_differences(records: list[dict], methods, iterations) -> dict:
    """``{"a - b": {budget: mean_ci}}``: the value of method ``a`` minus that of ``b`` on
    the same pair and seed, for the pairs of :data:`PAIRED` that were run."""
    value = _values(records)
    return {f"{a} - {b}": {str(n): mean_ci(list(_paired(value, a, b, n).values()))
                           for n in iterations}
            for a, b in PAIRED if a in methods and b in methods}


def first_budgets(records: list[dict], method: str, iterations, share: float = 0.99) -> dict:
    """``{(pair, seed): the smallest budget whose value reaches share x the run's value at
    the largest budget}`` (each budget is its own search with the same seed, so this
    reads the anytime curve at the budgets run)."""
    top, value = max(iterations), _values(records)
    out = {}
    for (m, n, p, s), v in value.items():
        if m == method and n == top:
            out[(p, s)] = next(k for k in sorted(iterations)
                               if (m, k, p, s) in value and value[(m, k, p, s)] >= share * v)
    return out


def iterations_to(records: list[dict], methods, iterations) -> dict:
    """Per method: the median of :func:`first_budgets` (the paper's "converges faster")
    and the share of runs reaching it by each budget: ``{"median", "by_budget", "n"}``."""
    out = {}
    for m in methods:
        first = list(first_budgets(records, m, iterations).values())
        if first:
            out[m] = {"median": float(np.median(first)), "n": len(first),
                      "by_budget": {str(n): float(np.mean([f <= n for f in first]))
                                    for n in sorted(iterations)}}
    return out


def curves(records: list[dict], methods, iterations, key: str) -> dict:
    """``{method: {budget: mean_ci of the records' key}}``."""
    return {m: {str(n): mean_ci([r[key] for r in records
                                 if r["method"] == m and r["iterations"] == n])
                for n in iterations} for m in methods}


def visits(records: list[dict], method: str, top: int, horizon: int = 5) -> dict:
    """``{(pair, seed): [2 * horizon, 2]}``: per layer the visits of the chosen node
    (V_Max) and of its most visited sibling (V_Other) at budget ``top``; layers a plan
    did not reach count 0."""
    out = {}
    for r in records:
        if r["method"] == method and r["iterations"] == top:
            vis = np.zeros((2 * horizon, 2))
            for layer, (a, b) in enumerate(r["visits_by_layer"][:2 * horizon]):
                vis[layer] = a, b
            out[(r["pair_index"], r["seed"])] = vis
    return out


def summarise(records: list[dict], methods, iterations, horizon: int = 5) -> dict:
    """The reward curve and, at the largest budget, paper Table II per method (with the
    iterations each method used, and IBR's rounds and share of converged runs)."""
    top = max(iterations)
    table = {}
    for m in methods:
        final = [r for r in records if r["method"] == m and r["iterations"] == top]
        if not final:
            continue
        vis = np.array(list(visits(records, m, top, horizon).values()))
        conv = [r["converged"] for r in final if r.get("converged") is not None]
        table[m] = {"v_max": vis[:, :, 0].mean(0).round(1).tolist(),
                    "v_other": vis[:, :, 1].mean(0).round(1).tolist(),
                    "max_depth": mean_ci([r["max_depth"] for r in final]),
                    "ego_reward": mean_ci([r["ego_reward"] for r in final]),
                    "safe_share": float(np.mean([r["safe"] for r in final])),
                    # a tree search spends its budget (records of other experiments
                    # may not say)
                    "iterations_used": mean_ci([r.get("iterations_used", r["iterations"])
                                                for r in final]),
                    "rounds": mean_ci([r.get("rounds", 1) for r in final]),
                    "converged_share": float(np.mean(conv)) if conv else None}
    return {"reward_vs_iterations": curves(records, methods, iterations, "ego_reward"),
            "at_max_iterations": table, "max_iterations": top}


def vmax_ratio(records: list[dict], a: str, b: str, top: int, seed: int = 0) -> list[dict]:
    """Per layer the ratio of mean V_Max of ``a`` over ``b`` (paper Table II's last row)
    with a 95% bootstrap interval that resamples whole pairs (each with all its seeds, as
    the seeds of a pair share its scene; ``BOOTSTRAP`` resamples from
    ``Generator(seed)``); ``None`` where ``b``'s mean is 0."""
    va, vb = visits(records, a, top), visits(records, b, top)
    runs = sorted(set(va) & set(vb))
    if not runs:
        return []
    pairs = sorted({p for p, _ in runs})
    # per pair: the sum of V_Max over its seeds and the number of seeds, for each method
    sa = np.array([sum(va[k][:, 0] for k in runs if k[0] == p) for p in pairs])
    sb = np.array([sum(vb[k][:, 0] for k in runs if k[0] == p) for p in pairs])
    idx = np.random.default_rng(seed).integers(len(pairs), size=(BOOTSTRAP, len(pairs)))
    out = []
    for layer in range(sa.shape[1]):
        den = sb[:, layer].sum()
        if den == 0:
            out.append({"ratio": None, "lo": None, "hi": None})
            continue
        boot = sa[idx, layer].sum(1) / np.maximum(sb[idx, layer].sum(1), 1e-12)
        out.append({"ratio": float(sa[:, layer].sum() / den),
                    "lo": float(np.percentile(boot, 2.5)),
                    "hi": float(np.percentile(boot, 97.5))})
    return out


def _verdict(c: dict, null: float = 0.0) -> str:
    if not c["n"]:
        return "not run"
    if c["n"] < 2:  # one pair has no interval
        return "not shown"
    lo, hi = c["mean"] - c["ci95"], c["mean"] + c["ci95"]
    return "reproduced" if lo > null else "opposite" if hi < null else "not shown"


def _by_pair(diffs: dict) -> dict:
    """``mean_ci`` over the pairs of ``{(pair, seed): difference}``: each pair's mean
    over its seeds is one observation (the seeds of a pair share its scene, so they are
    not independent), with ``runs``, the number of pair x seed runs."""
    pairs = sorted({p for p, _ in diffs})
    per_pair = [np.mean([v for (q, _), v in diffs.items() if q == p]) for p in pairs]
    return mean_ci(per_pair) | {"runs": len(diffs)}


def claims(records: list[dict], methods, iterations) -> list[dict]:
    """The paper's search claims at the largest budget, each a paired difference on the
    same pair and seed, its 95% interval over the *pairs* (:func:`_by_pair`: ``n`` is the
    number of pairs) and a verdict (``reproduced``: the interval is on the claimed side
    of 0; ``opposite``: on the other side; ``not shown``): deeper search (max depth,
    guided - MCTS); higher value (guided - MCTS); faster convergence (log10 of the budget
    reaching 99% of the run's own top value, MCTS - guided, so > 0 is faster); both joint
    methods above IBR (each joint method - IBR, capped and converged)."""
    top = max(iterations)
    depth, value = _values(records, "max_depth"), _values(records)
    out = []

    def paired(table, a, b):
        return _paired(table, a, b, top)

    def add(claim, a, b, diffs):
        c = _by_pair(diffs)
        out.append({"claim": claim, "a": a, "b": b, **c, "verdict": _verdict(c)})

    for a in (m for m in GUIDED if m in methods and "mcts" in methods):
        add("deeper search", a, "mcts", paired(depth, a, "mcts"))
        add("higher value", a, "mcts", paired(value, a, "mcts"))
        fa, fb = (first_budgets(records, m, iterations) for m in (a, "mcts"))
        add("faster convergence", a, "mcts",
            {k: np.log10(fb[k]) - np.log10(fa[k]) for k in fa if k in fb})
    for ibr in (m for m in ("ibr", "ibr-converged") if m in methods):
        for a in (m for m in JOINT if m in methods):
            add("above IBR", a, ibr, paired(value, a, ibr))
    return out


def by_game(records: list[dict], methods, iterations) -> dict:
    """The value curves and paired differences on the pairs that hold a game
    (``interaction_gain`` > 0) and on those that do not: ``{"game" | "no game": {"pairs",
    "value_vs_iterations", "paired_differences", "claims"}}``."""
    out = {}
    for name, keep in (("game", True), ("no game", False)):
        part = [r for r in records
                if (r["interaction_gain"] is not None and r["interaction_gain"] > 0) == keep]
        out[name] = {"pairs": len({r["pair_index"] for r in part}),
                     "value_vs_iterations": curves(part, methods, iterations,
                                                   "ego_value_vs_best_response"),
                     "paired_differences": paired_differences(part, methods, iterations),
                     "claims": claims(part, methods, iterations) if part else []}
    return out


def wall_ms(records: list[dict], timings: list[dict], method: str, iterations: int) -> dict:
    """Mean wall time per plan of ``method`` at ``iterations``, from ``run.json``."""
    wall = {t["job_index"]: t["wall_time_s"] for t in timings}
    return mean_ci([1000 * wall[r["job_index"]] for r in records
                    if r["method"] == method and r["iterations"] == iterations
                    and r["job_index"] in wall])
