"""``phmcts evaluate-law``: the learned law against the search law and a reference of many
searches on loops never trained on, and the belief's calibration (:mod:`.law_eval`)."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from data.errors import DataError

from .train_cmd import add_source_args


def add_evaluate_law(sub, positive_int, non_negative_int) -> None:
    from ..wiring.loops import add_contest_args
    from ..wiring.vocabulary import SPLITS, budget
    p = sub.add_parser("evaluate-law", help="the learned law against the search law and "
                       "a reference of many searches, and the belief's calibration")
    add_source_args(p)
    p.add_argument("--split", choices=SPLITS, default="val")
    p.add_argument("--pairs", type=positive_int, default=10)
    p.add_argument("--presets", default="courteous-opponent,both-egoistic")
    p.add_argument("--gammas", default="0,0.2,0.5,0.8,1",
                   help="gammas the laws are compared at (the truth added)")
    p.add_argument("--draws", type=positive_int, default=8,
                   help="reference searches per gamma and state")
    p.add_argument("--until", type=float, default=1.5, metavar="S",
                   help="seconds of each loop whose states are scored")
    p.add_argument("--sbc", type=non_negative_int, default=30, metavar="N",
                   help="calibration loops with gammas drawn from the prior (0: none)")
    p.add_argument("--sbc-at", default="1.5,8", metavar="S,S",
                   help="times at which the truth's rank in the posterior is read")
    p.add_argument("--iterations", type=budget, default=30000)
    add_contest_args(p)
    p.add_argument("--law", metavar="PT", help="the learned law (default: the shipped one)")
    p.add_argument("--checkpoint", metavar="PATH", help="the predictor")
    p.add_argument("--workers", type=positive_int, default=1)
    p.add_argument("--seed", type=non_negative_int, default=0)
    p.add_argument("--quick", action="store_true",
                   help="1 pair, 0.3 s, 2 draws of 1,000 iterations, 2 calibration loops")
    p.add_argument("--json", action="store_true")
    p.add_argument("--out", metavar="DIR", help="results.json, report.md, calibration.png")
    p.set_defaults(run=cmd_evaluate_law)


def _eval_jobs(args, pairs: list[dict]) -> tuple[list[dict], list[dict]]:
    from planner.inference.inference import InferenceConfig

    from ..wiring.loops import parse_presets
    from ..experiments.identifiability import parse_gammas
    from ..wiring.vocabulary import PRESETS
    presets, gammas = parse_presets(args.presets), parse_gammas(args.gammas)
    base = {"data_root": args.data_root, "checkpoint": args.checkpoint, "law": args.law,
            "iterations": args.iterations, "traffic": "none"}
    laws = [base | {"pair": p, "pair_index": i, "seed": args.seed, "preset": name,
                    "gamma_opponent": PRESETS[name][1], "gammas": gammas,
                    "draws": args.draws, "until_s": args.until}
            for i, p in enumerate(pairs) for name in presets]
    grid = InferenceConfig().candidates
    rng = np.random.default_rng(args.seed)
    at = _sbc_times(args.sbc_at)
    sbc = [base | {"pair": pairs[n % len(pairs)], "pair_index": n % len(pairs),
                   "seed": args.seed + 1 + n, "gamma_ego": float(rng.choice(grid)),
                   "gamma_opponent": float(rng.choice(grid)), "at_s": at}
           for n in range(args.sbc)]
    return laws, sbc


SBC_MAX_S = 8.0  # the SBC loops' times, within the 8 s loops every other law run measures


def _sbc_times(text: str) -> list[float]:
    """``--sbc-at``: the loop times (s) at which the posterior's truth rank is read, each
    in (0, 8]."""
    try:
        at = sorted({float(t) for t in text.split(",") if t.strip()})
    except ValueError:
        at = []
    if not at or not all(0 < t <= SBC_MAX_S for t in at):
        raise DataError(f"bad --sbc-at {text!r}: a comma list of times in (0, {SBC_MAX_S:g}] s")
    return at


def _law_summary(records: list[dict]) -> dict:
    out = {}
    for name in ("learned", "search", "reference"):
        s = [r["scores"][name] for r in records]
        n = sum(r["steps"] for r in records)
        out[name] = {"kl_to_reference": round(sum(x["kl_sum"] for x in s)
                                              / max(1, sum(x["kl_n"] for x in s)), 4),
                     "nats_per_observation": round(sum(x["nats_sum"] for x in s) / max(n, 1), 4),
                     "agreement": round(sum(x["agree"] for x in s) / max(n, 1), 4)}
    return out


def _difference(records: list[dict]) -> dict:
    """The learned law minus the search law, paired over loops (each loop's nats per
    observation at the truth and KL to the reference): ``{mean, ci95, n}`` each, the
    interval normal over loops."""
    from ..experiments.common import mean_ci

    def per_loop(name: str, key: str) -> np.ndarray:
        if key == "nats":
            return np.array([r["scores"][name]["nats_sum"] / max(r["steps"], 1)
                             for r in records])
        return np.array([r["scores"][name]["kl_sum"] / max(r["scores"][name]["kl_n"], 1)
                         for r in records])
    return {metric: {k: (round(v, 4) if isinstance(v, float) else v)
                     for k, v in mean_ci(per_loop("learned", key) - per_loop("search", key)
                                         ).items()}
            for metric, key in (("nats_per_observation", "nats"), ("kl_to_reference", "kl"))}


def _evidence(records: list[dict]) -> dict:
    """Per preset and compared gamma: the evidence for the truth by ``until`` (median over
    loops) under each law, and the learned law's share of the ideal observer's."""
    out = {}
    for name in sorted({r["preset"] for r in records}):
        rows = [r for r in records if r["preset"] == name]
        per = {}
        for i, g in enumerate(rows[0]["gammas"]):
            if i == rows[0]["truth"]:
                continue
            ev = {k: [r["scores"][k]["evidence"][i] for r in rows]
                  for k in ("learned", "search", "reference")}
            total = sum(ev["reference"])
            per[f"{g:g}"] = {k: round(float(np.median(v)), 3) for k, v in ev.items()} | {
                "learned_share": None if total <= 0 else round(sum(ev["learned"]) / total, 3)}
        out[name] = per
    return out


def cmd_evaluate_law(args) -> int:
    """A synthetic layout's files are written to a temporary folder for the run."""
    import tempfile

    from data.synth_layouts import LAYOUTS
    if args.scenario not in LAYOUTS:
        return _evaluate(args)
    with tempfile.TemporaryDirectory(prefix="phmcts-synthetic-") as tmp:
        from ..wiring.synth_sources import roots_of
        args.data_root = roots_of(None, (args.scenario,), tmp)[0][0]
        return _evaluate(args)


def _evaluate(args) -> int:
    from ..wiring import adapters
    from ..wiring.loops import contested_pairs
    from ..experiments.common import run_jobs
    from .scores import run_law_job, run_sbc_job, sbc_summary
    from models.law_net import load_law
    if not args.data_root:
        raise DataError("--data-root is required (or set INTERACTION_ROOT) for a dataset's "
                        "scenario; a synthetic layout needs none (`phmcts synth --list`)")
    if not 0 < args.until <= 8:
        raise DataError("--until must be in (0, 8] s")
    _sbc_times(args.sbc_at)  # (before any work)
    out = None
    if args.out:
        from data.outputs import check_folder
        out = check_folder(args.out)
    if args.quick:
        args.pairs, args.until, args.draws = 1, min(args.until, 0.3), min(args.draws, 2)
        args.iterations, args.sbc = min(args.iterations, 1000), min(args.sbc, 2)
    args.law = str(args.law or adapters.DEFAULT_LAW)
    meta = load_law(args.law)[4]
    t0 = time.perf_counter()
    pairs = contested_pairs(args)
    laws, sbc = _eval_jobs(args, pairs)
    records = run_jobs(run_law_job, laws, args.workers, "law loops")
    cal = run_jobs(run_sbc_job, sbc, args.workers, "calibration loops") if sbc else []
    doc = {"scenario": args.scenario, "split": args.split, "pairs": len(pairs),
           "states": sum(r["steps"] for r in records), "laws": _law_summary(records),
           "learned_minus_search": _difference(records),
           "evidence": _evidence(records),
           "calibration": sbc_summary(cal, sbc[0]["at_s"]) if cal else None,
           "checkpoint": {"path": args.law} | {k: meta.get(k) for k in (
               "train_wall_s", "threads", "states", "searches", "noise_floor")},
           "wall_time_s": round(time.perf_counter() - t0, 1)}
    if out is not None:
        _write_eval(out, doc, records, cal, getattr(args, "command_line", None))
    if args.json:
        print(json.dumps(doc))
    else:
        _print_eval(doc, len(records), args.until)
    return 0


def _print_eval(doc: dict, loops: int, until: float) -> None:
    print(f"{doc['states']} states of {loops} loops ({doc['scenario']}, {doc['split']}):")
    for name, v in doc["laws"].items():
        print(f"  {name:9s} KL to reference {v['kl_to_reference']:.3f}, nats/obs at the truth "
              f"{v['nats_per_observation']:.3f}, agreement {v['agreement']:.1%}")
    d = doc["learned_minus_search"]["nats_per_observation"]
    print(f"  learned - search, nats/obs at the truth per loop: {d['mean']:+.3f} ± "
          f"{d['ci95']:.3f} ({d['n']} loops)")
    for name, per in doc["evidence"].items():
        print(f"  evidence by {until:g} s, {name}: " + "; ".join(
            f"vs {g}: learned {v['learned']:.2f} / ideal {v['reference']:.2f}"
            for g, v in per.items()))
    for t, c in (doc["calibration"] or {}).items():
        print(f"  calibration at {t} s: ranks {c['histogram']} (chi2 p {c['chi2_p']}, "
              f"KS p {c['ks_p']})")


def _write_eval(out: Path, doc: dict, records: list, cal: list, command) -> None:
    from data.outputs import write_text
    from data.plotting import save

    from ..experiments.store import write_json
    from .plot import plot_calibration
    out.mkdir(parents=True, exist_ok=True)
    write_json(out / "results.json", doc | {"command": command, "records": records,
                                            "calibration_records": cal})
    if cal:
        save(plot_calibration(cal, list(doc["calibration"])), out / "calibration.png")
    write_text(out / "report.md", report_text(doc | {"command": command}))


def report_text(doc: dict) -> str:
    """The run's ``report.md``: the three laws, the evidence, the calibration."""
    lines = ["# The learned law against the search law", "", f"Command: `{doc['command']}`",
             "", f"{doc['states']} states of {doc['pairs']} contested pairs of "
             f"{doc['scenario']} ({doc['split']} files); the reference: searches of the "
             "opponent's own game per gamma and state, smoothed by half a draw.", "",
             "| law | KL to the reference | nats per observation at the truth | agreement |",
             "| --- | --- | --- | --- |"]
    for name, v in doc["laws"].items():
        lines.append(f"| {name} | {v['kl_to_reference']:.3f} | "
                     f"{v['nats_per_observation']:.3f} | {v['agreement']:.1%} |")
    d = doc["learned_minus_search"]
    lines += ["", "Learned minus search, paired over loops (mean ± 95%): nats per observation "
              f"at the truth {d['nats_per_observation']['mean']:+.3f} ± "
              f"{d['nats_per_observation']['ci95']:.3f}, KL to the reference "
              f"{d['kl_to_reference']['mean']:+.3f} ± {d['kl_to_reference']['ci95']:.3f} "
              f"({d['nats_per_observation']['n']} loops)."]
    lines += ["", "Evidence for the truth by the end of the scored seconds (median over "
              "loops, nats; *share*: the learned law's sum over the ideal observer's):", "",
              "| preset | against | learned | search | ideal observer | share |",
              "| --- | --- | --- | --- | --- | --- |"]
    for name, per in doc["evidence"].items():
        for g, v in per.items():
            share = "–" if v["learned_share"] is None else f"{v['learned_share']:.2f}"
            lines.append(f"| {name} | {g} | {v['learned']:.2f} | {v['search']:.2f} | "
                         f"{v['reference']:.2f} | {share} |")
    if doc.get("calibration"):
        lines += ["", "Calibration (the truth's rank in the posterior over loops with "
                  "gammas drawn from the prior; uniform when calibrated):", "",
                  "| at | loops | histogram (5 bins) | chi-square p | KS p |",
                  "| --- | --- | --- | --- | --- |"]
        for t, c in doc["calibration"].items():
            lines.append(f"| {t} s | {c['n']} | {c['histogram']} | {c['chi2_p']} | "
                         f"{c['ks_p']} |")
        lines += ["", "![calibration](calibration.png)"]
    return "\n".join(lines) + "\n"
