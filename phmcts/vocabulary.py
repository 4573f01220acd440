"""The command line's vocabulary, defined once where the code it names lives and used by
every parser: methods, heuristics, range spaces and presets (:mod:`planner.game.config`),
splits (:mod:`data.dataset`), the argparse types of whole numbers and budgets, and the
inference's ablation switches (``simulate`` and ``experiment closed-loop``).

Importing this is light: :mod:`planner.game.config` loads numpy but not numba.
"""

from __future__ import annotations

import argparse

from data.dataset import SPLITS
from data.errors import DataError
from data.traffic import TRAFFIC_SOURCES
from models.calibration import CALIBRATIONS
from training.stream import EVAL_CALIBRATIONS
from planner.game.config import (GUIDING, HEURISTICS, MAX_ITERATIONS, METHODS, PRESETS,
                                 RANGE_SPACES)

__all__ = ["SPLITS", "TRAFFIC_SOURCES", "add_traffic_arg", "add_calibration_arg", "GUIDING", "HEURISTICS", "MAX_ITERATIONS", "METHODS", "PRESETS",
           "RANGE_SPACES", "INFERENCE_SWITCHES", "LANE_ENCODERS", "CALIBRATIONS", "EVAL_CALIBRATIONS", "LOOP_CALIBRATIONS", "non_negative_int", "positive_int", "at_most", "budget",
           "add_inference_args", "add_searches_arg", "add_law_args", "from_flags", "inference_config",
           "loop_law"]

INFERENCE_SWITCHES = ("law", "searches", "run_length", "evidence_weight", "iterations", "temperature",
                      "pool_width", "lapse", "prune")
LOOP_CALIBRATIONS = ("banded", "online")  # the loop's predictions: as fitted, or tracked
LANE_ENCODERS = ("flat", "pointnet")  # models.net.LANE_ENCODERS, spelt here without torch


def non_negative_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if v < 0:
        raise argparse.ArgumentTypeError(f"expected a number >= 0, got {v}")
    return v


def positive_int(text: str) -> int:
    v = non_negative_int(text)
    if v == 0:
        raise argparse.ArgumentTypeError("expected a number >= 1, got 0")
    return v


def at_most(limit: int, what: str):
    """An argparse type: a whole number from 1 to ``limit`` (``what`` names the bound's
    reason in the message), so that a count is refused before it is allocated."""
    def parse(text: str) -> int:
        v = positive_int(text)
        if v > limit:
            raise argparse.ArgumentTypeError(f"at most {limit:,} ({what}), got {v:,}")
        return v
    return parse


budget = at_most(MAX_ITERATIONS, "a tree takes about 220 bytes an iteration")
budget.__doc__ = "An iteration budget: 1 to :data:`~planner.game.config.MAX_ITERATIONS`."


def add_traffic_arg(p) -> None:
    """``--traffic predicted|log|none`` (``plan``, ``simulate`` and the experiments)."""
    p.add_argument("--traffic", choices=TRAFFIC_SOURCES, default="predicted",
                   help="the other recorded vehicles the safety check includes: the "
                        "predictor's modes from their histories (default), their recorded "
                        "futures (an oracle) or none (the two-car world)")


def add_calibration_arg(p) -> None:
    """``--calibration banded|online`` of the loop's predictions (``simulate`` and the
    experiments; :mod:`phmcts.online`)."""
    p.add_argument("--calibration", choices=LOOP_CALIBRATIONS, default="banded",
                   help="the predictions' covariances: the offline calibration as fitted, "
                        "or online (tracked from the recording's resolved predictions, "
                        "warmed up on the file before the start frame)")


def add_inference_args(p) -> None:
    """The inference's ablation switches (``experiment closed-loop`` and ``simulate``)."""
    from planner.inference.inference import LAW_SOURCES, RUN_LENGTHS, InferenceConfig
    p.add_argument("--law", choices=LAW_SOURCES, default="search",
                   help="inference: each candidate's law of the opponent's first action "
                        "from searches (default; the switches below tune it) or from the "
                        "learned law (--law-checkpoint; not yet the default: it holds the "
                        "belief less often, docs/law.md)")
    p.add_argument("--law-checkpoint", metavar="PT",
                   help="the learned law (default: checkpoints/law_ft.pt)")
    p = p.add_argument_group(
        "inference ablations", "the search law's variants measured against its defaults "
        "(docs/results: Closed loop, Opponent model); the defaults are the measured best")
    add_searches_arg(p)
    p.add_argument("--run-length", type=float, default=None, metavar="L",
                   help="inference: observations per independent decision (default per "
                        "law: " + ", ".join(f"{k} {v:g}" for k, v in RUN_LENGTHS.items()) + ")")
    p.add_argument("--no-evidence-weight", action="store_true",
                   help="inference: every observation counts fully (lambda = 1)")
    p.add_argument("--inference-iterations", type=budget, metavar="N",
                   help="inference: iterations per search (default: the planners')")
    p.add_argument("--prune", type=float, default=InferenceConfig.prune, metavar="P",
                   help="inference, one search per candidate: a candidate below P times "
                        "the largest weight is not searched (in [0, 1))")
    add_law_args(p)


def add_searches_arg(p, modes: tuple[str, ...] | None = None) -> None:
    """``--searches estimate|candidates`` (or only ``modes``)."""
    from planner.inference.inference import SEARCHES, InferenceConfig
    what = {"estimate": "one search at the estimate", "candidates": "one per candidate"}
    modes = modes or SEARCHES
    p.add_argument("--searches", choices=modes, default=InferenceConfig.searches,
                   help="inference: " + "; ".join(f"{m}: {what[m]}" for m in modes))


def add_law_args(p) -> None:
    """The law's ``--temperature``, ``--pool-width`` and ``--lapse`` (default: the
    mode's, :data:`planner.inference.inference.LAWS`)."""
    from planner.inference.inference import LAWS
    laws = "; ".join(f"{m}: {', '.join(f'{v:g}' for v in law)}" for m, law in LAWS.items())
    p.add_argument("--temperature", type=float, metavar="T",
                   help="inference: the law's rationality T (> 0; `experiment opponent-model` "
                        f"fits it). Defaults per --searches (T, H, E): {laws}")
    p.add_argument("--pool-width", type=float, metavar="H",
                   help="inference: each candidate's law pooled over the searched "
                        "candidates within about H of its gamma (>= 0; 0: its own)")
    p.add_argument("--lapse", type=float, metavar="E",
                   help="inference: the share of actions the law takes at random, in [0, 1)")


def from_flags(build, /, *args, **kwargs):
    """``build(*args, **kwargs)`` for a config made from command-line values: its
    ``ValueError`` (a field out of range) is bad input, a :class:`DataError` (exit 2)."""
    try:
        return build(*args, **kwargs)
    except DataError:
        raise
    except ValueError as e:
        raise DataError(str(e)) from None


def inference_config(args):
    """The :class:`planner.inference.InferenceConfig` of the ablation switches (its
    fields :data:`INFERENCE_SWITCHES`)."""
    from planner.inference.inference import InferenceConfig
    if args.law == "learned" and args.searches != "estimate":
        raise DataError("--searches is a switch of --law search")
    return from_flags(InferenceConfig, law=args.law, searches=args.searches,
                      run_length=args.run_length, evidence_weight=not args.no_evidence_weight,
                      iterations=args.inference_iterations, temperature=args.temperature,
                      pool_width=args.pool_width, lapse=args.lapse, prune=args.prune)


def loop_law(inference, checkpoint=None):
    """The learned law the loop needs for ``inference`` (an
    :class:`~planner.inference.InferenceConfig`), or None for the search law."""
    if inference.law != "learned":
        return None
    from .adapters import opponent_law
    return opponent_law(checkpoint)
