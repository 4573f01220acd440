"""The summary and the report of ``phmcts experiment inference-value``
(:mod:`phmcts.experiments.inference_value`, whose docstring defines every figure): the
statistics over beliefs, paired, with the bootstrap of the share of the gap inference
closes; the report's tables and its figure."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from data.outputs import write_text
from data.plotting import new_axes, save

from .common import ci_text, mean_ci

ROLES = ("leader", "follower")
METRICS = ("ego_realised_reward", "opponent_realised_reward", "ego_egoism",
           "opponent_egoism", "welfare", "ego_time_to_clear_s", "opponent_time_to_clear_s",
           "ego_progress_m", "ego_max_abs_accel", "ego_rms_accel", "ego_max_abs_jerk",
           "ego_rms_jerk", "min_ttc_s", "collisions", "at_fault", "opponent_collisions",
           "opponent_at_fault", "min_distance_m")
VALUE_METRICS = ("ego_realised_reward", "welfare")
BOOTSTRAP = 2000


def _key(r: dict) -> tuple:
    return r["pair_index"], r["seed"], r.get("role", "leader"), r["group"], r["draw"], \
        r["gamma_ego"]


def _stats(values) -> dict:
    v = np.asarray([np.nan if x is None else x for x in values], dtype=float)
    out = mean_ci(v)
    out["median"] = float(np.median(v[np.isfinite(v)])) if out["n"] else None
    return out


def _paired(by_mode: dict, a: str, b: str, metric: str) -> tuple[np.ndarray, np.ndarray]:
    """``(pair indices [L], a - b [L])`` over the loops both modes ran (finite only)."""
    keys = sorted(set(by_mode.get(a, {})) & set(by_mode.get(b, {})))
    d = np.array([np.nan if by_mode[a][k][metric] is None or by_mode[b][k][metric] is None
                  else by_mode[a][k][metric] - by_mode[b][k][metric] for k in keys], float)
    pairs = np.array([k[0] for k in keys], int)
    ok = np.isfinite(d)
    return pairs[ok], d[ok]


def _share(by_mode: dict, metric: str) -> dict:
    """The fixed-to-oracle gap of ``metric`` and the share of it inference closes, with
    a paired bootstrap over pairs (see the module docstring)."""
    pi, gap = _paired(by_mode, "oracle", "fixed", metric)
    pj, gain = _paired(by_mode, "infer", "fixed", metric)
    g = mean_ci(gap)
    out = {"gap": g["mean"], "gap_ci95": g["ci95"], "n": g["n"],
           "significant": bool(g["n"] > 1 and abs(g["mean"]) > g["ci95"])}
    if not (g["n"] and len(gain)) or set(pi.tolist()) != set(pj.tolist()):
        return out | {"share": None, "ci95": None}
    pairs = np.unique(pi)
    rng = np.random.default_rng(0)
    ratios = []
    for _ in range(BOOTSTRAP):
        pick = rng.choice(pairs, len(pairs))
        num = np.concatenate([gain[pj == p] for p in pick]).mean()
        den = np.concatenate([gap[pi == p] for p in pick]).mean()
        if den != 0:
            ratios.append(num / den)
    share = float(gain.mean() / gap.mean()) if gap.mean() != 0 else None
    lo, hi = (np.percentile(ratios, [2.5, 97.5]) if ratios else (np.nan, np.nan))
    return out | {"share": share, "ci95": [float(lo), float(hi)]}


def summarise(rows: list[dict], modes: list[str]) -> dict:
    by_mode = {m: {_key(r): r for r in rows if r["mode"] == m} for m in modes}
    out = {"loops": len(rows),
           "modes": {m: {k: _stats([r[k] for r in by_mode[m].values()]) for k in METRICS}
                     for m in modes}}
    if "oracle" in modes:
        out["regret"] = {m: {k: mean_ci(_paired(by_mode, "oracle", m, k)[1]) for k in METRICS}
                         for m in modes if m != "oracle"}
        out["same_first"] = {m: mean_ci([float(r["first_through"] == by_mode["oracle"][k]
                                               ["first_through"]) for k, r in by_mode[m].items()
                                         if k in by_mode["oracle"]]) for m in modes}
    if {"oracle", "fixed", "infer"} <= set(modes):
        out["value_of_inference"] = {k: _share(by_mode, k) for k in VALUE_METRICS}
    fixed = [m for m in modes if m.startswith("fixed")]
    if "oracle" not in modes and len(fixed) > 1:  # (a recorded human): hindsight's bound
        best = max(fixed, key=lambda m: out["modes"][m]["ego_realised_reward"]["mean"] or -1e9)
        out["best_fixed"] = {"mode": best, **{
            f"infer_minus_{name}": {k: mean_ci(_paired(by_mode, "infer", m, k)[1])
                                    for k in METRICS}
            for name, m in (("fixed", "fixed"), ("best_fixed", best)) if "infer" in modes}}
    replaced = [r["replaced"] for r in by_mode[modes[0]].values() if "replaced" in r]
    if replaced:
        out["replaced"] = {k: _stats([h[k] for h in replaced]) for k in replaced[0]}
    exp = [r for r in rows if r["expected_first"] is not None]
    if exp:
        out["paper_order"] = {m: mean_ci([float(r["first_through"] == r["expected_first"])
                                          for r in exp if r["mode"] == m]) for m in modes}
    return out


def aggregate(records: list[dict], settings: dict) -> dict:
    groups = [g for g in settings["presets"] + ["grid", "drawn"] + [f"log-{r}" for r in ROLES]
              if any(r["group"] == g for r in records)]
    return summarise(records, settings["modes"]) | {"by_group": {
        g: summarise([r for r in records if r["group"] == g], settings["modes"])
        for g in groups}}


def plot_gaps(summary: dict, ax=None):
    """The fixed-to-oracle gap (and the infer-to-oracle regret) of the ego's realised
    reward and the welfare, per group, with 95% intervals."""
    ax = new_axes(ax, (7, 4))
    groups = ["all"] + list(summary["by_group"])
    x = np.arange(len(groups))
    for j, (metric, color) in enumerate((("ego_realised_reward", "tab:blue"),
                                         ("welfare", "tab:green"))):
        for k, (mode, hatch) in enumerate((("fixed", ""), ("infer", "//"))):
            cells = [(summary if g == "all" else summary["by_group"][g]).get(
                "regret", {}).get(mode, {}).get(metric, {"mean": None}) for g in groups]
            mu = [c["mean"] if c.get("mean") is not None else np.nan for c in cells]
            ci = [c.get("ci95") or 0.0 for c in cells]
            ax.bar(x + (2 * j + k - 1.5) * 0.2, mu, 0.2, yerr=ci, color=color, hatch=hatch,
                   alpha=0.8, label=f"{metric}: oracle - {mode}")
    ax.axhline(0, color="black", lw=0.8)
    ax.set_xticks(x, groups, fontsize=8)
    ax.set_ylabel("oracle - mode (reward units)")
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3, axis="y")
    return ax


def _value_cell(v: dict) -> str:
    gap = f"{v['gap']:+.3f} ± {v['gap_ci95']:.3f}" if v["n"] else "–"
    if v.get("share") is None:
        return f"{gap} | –"
    lo, hi = v["ci95"]
    sig = "" if v["significant"] else " (gap not significant)"
    return f"{gap} | {v['share']:.2f} [{lo:.2f}, {hi:.2f}]{sig}"


def _step_text(records: list[dict], timings: list[dict], mode: str) -> str:
    """``infer 43 ± 1 (inference 17 ± 0)``: the ego's step of ``mode``'s loops."""
    mine = {r["job_index"] for r in records if r["mode"] == mode}
    cell = {k: ci_text(mean_ci([t[k] for t in timings if t["job_index"] in mine]), ".0f")
            for k in ("ego_step_ms_median", "inference_ms_median")}
    return f"{mode} {cell['ego_step_ms_median']} (inference {cell['inference_ms_median']})"


LOG_METRICS = ("ego_realised_reward", "ego_time_to_clear_s", "ego_max_abs_accel",
               "ego_max_abs_jerk", "collisions", "at_fault")


def _log_lines(s: dict) -> list[str]:
    """Against recorded humans: infer against fixed and the best fixed belief in
    hindsight (paired), and the human the ego replaced (empty without such groups)."""
    groups = [(n, g) for n, g in [("all", s)] + list(s["by_group"].items()) if "best_fixed" in g]
    if not groups:
        return []
    lines = ["Against the recorded humans: infer minus fixed (0.5) and minus the best fixed "
             "gamma in hindsight (paired, mean ± 95%), and the human the ego replaced "
             "(from the recording, over the loop's steps):", "",
             "| group | best fixed | " + " | ".join(f"infer - fixed: {k}" for k in LOG_METRICS)
             + " | infer - best: ego reward | replaced: time to clear [s] | replaced: max "
             "abs accel | replaced: max abs jerk |", "|" + " --- |" * (len(LOG_METRICS) + 6)]
    for name, g in groups:
        b, h = g["best_fixed"], g.get("replaced", {})
        lines.append(f"| {name} | {b['mode']} | " + " | ".join(
            ci_text(b["infer_minus_fixed"][k], ".3f") for k in LOG_METRICS)
            + f" | {ci_text(b['infer_minus_best_fixed']['ego_realised_reward'], '.3f')} | "
            + " | ".join(ci_text(h[k], ".2f") if k in h else "–" for k in
                         ("time_to_clear_s", "max_abs_accel", "max_abs_jerk")) + " |")
    return lines + [""]


def report(doc: dict, timings: list[dict], out: Path) -> str:
    s, st = doc["summary"], doc["settings"]
    save(plot_gaps(s), out / "gaps.png")
    lines = ["# Value of inference", "", f"Command: `{doc['command']}`", "",
             f"{st['n_pairs']} contested pairs of {st['scenario']} ({st['split']} files) x "
             f"{st['seeds']} seeds x ({', '.join(st['presets'])} and {st['draws']} drawn "
             f"gamma pairs) x beliefs {', '.join(st['modes'])}; {st['heuristic']} heuristic, "
             f"{st['iterations']} iterations per plan, {st['duration_s']} s loops.", "",
             "| group | loops | belief | ego realised reward | welfare | ego time to clear "
             "[s] | ego max abs jerk | min TTC [s] | ego collisions (with the opponent or "
             "the traffic) | of them at fault | paper's order |",
             "| --- |" + " --- |" * 10]
    for name, g in [("all", s)] + list(s["by_group"].items()):
        for m, c in g["modes"].items():
            order = ci_text(g["paper_order"][m]) if "paper_order" in g else "–"
            lines.append(f"| {name} | {c['welfare']['n']} | {m} | "
                         f"{ci_text(c['ego_realised_reward'], '.3f')} | "
                         f"{ci_text(c['welfare'], '.3f')} | {ci_text(c['ego_time_to_clear_s'])} | "
                         f"{ci_text(c['ego_max_abs_jerk'], '.1f')} | {ci_text(c['min_ttc_s'])} | "
                         f"{ci_text(c['collisions'], '.3f')} | {ci_text(c['at_fault'], '.3f')} | "
                         f"{order} |")
    lines += ["", "The fixed-to-oracle gap (oracle - fixed, paired, mean ± 95%) and the share "
              "of it inference closes, (infer - fixed) / (oracle - fixed), with its paired "
              "bootstrap interval over pairs:", "",
              "| group | ego reward gap | share closed | welfare gap | share closed | "
              "who passed first as the oracle's (infer / fixed) |",
              "| --- | --- | --- | --- | --- | --- |"]
    for name, g in [("all", s)] + list(s["by_group"].items()):
        if "value_of_inference" not in g or "same_first" not in g:
            continue
        v = g["value_of_inference"]
        same = g["same_first"]
        lines.append(f"| {name} | {_value_cell(v['ego_realised_reward'])} | "
                     f"{_value_cell(v['welfare'])} | {ci_text(same['infer'])} / "
                     f"{ci_text(same['fixed'])} |")
    lines += _log_lines(s)
    lines += ["", "The ego's step (median per loop, then mean ± 95% over loops, ms): "
              + ", ".join(_step_text(doc["records"], timings, m) for m in st["modes"]) + ".",
              "", "![oracle minus each belief](gaps.png)", ""]
    text = "\n".join(lines) + "\n"
    write_text(out / "report.md", text)
    return text
