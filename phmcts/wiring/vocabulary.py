"""The command line's vocabulary, defined once where the code it names lives and used by
every parser: methods, heuristics, range spaces and presets (:mod:`planner.game.config`),
splits (:mod:`data.dataset`), the argparse types of whole numbers and budgets, and the
inference's ablation switches (``simulate`` and ``experiment closed-loop``).

Importing this is light: :mod:`planner.game.config` loads numpy but not numba.
"""

from __future__ import annotations

import argparse
import math

from data.dataset import SPLITS
from data.errors import DataError
from data.traffic import TRAFFIC_SOURCES
from models.calibration import CALIBRATIONS
from training.stream import EVAL_CALIBRATIONS
from planner.game.config import (DRIVERS, GUIDING, HEURISTICS, LATERAL_ACCEL_MPS2,
                                 MAX_ITERATIONS, METHODS, PRESETS, RANGE_SPACES)

__all__ = ["SPLITS", "TRAFFIC_SOURCES", "add_traffic_arg", "add_calibration_arg",
           "add_lateral_accel_arg", "GUIDING", "HEURISTICS", "MAX_ITERATIONS", "METHODS", "PRESETS",
           "RANGE_SPACES", "INFERENCE_SWITCHES", "LANE_ENCODERS", "CALIBRATIONS", "EVAL_CALIBRATIONS", "LOOP_CALIBRATIONS", "non_negative_int", "positive_int", "at_most", "budget",
           "add_inference_args", "add_driver_arg", "add_jerk_arg", "jerk_limit", "add_law_source_args", "add_searches_arg",
           "belief_of", "add_law_args", "from_flags", "inference_config", "loop_law"]

INFERENCE_SWITCHES = ("law", "searches")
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


def choices(text: str, allowed, flag: str) -> list[str]:
    """A comma list of names from ``allowed`` (``--flag``'s value; one line naming a bad
    one, or none given, otherwise)."""
    names = [t.strip() for t in text.split(",") if t.strip()]
    bad = [n for n in names if n not in allowed]
    if bad or not names:
        raise DataError(f"--{flag}: {', '.join(bad) or 'none'} is not among "
                        f"{', '.join(allowed)}")
    return names


def add_traffic_arg(p) -> None:
    """``--traffic predicted|log|none`` (``plan``, ``simulate`` and the experiments)."""
    p.add_argument("--traffic", choices=TRAFFIC_SOURCES, default="predicted",
                   help="the other recorded vehicles the safety check includes: the "
                        "predictor's modes from their histories (default), their recorded "
                        "futures (an oracle) or none (the two-car world)")


def lateral_accel(text: str) -> float:
    """An argparse type: a lateral acceleration in m/s^2, > 0 (``inf``: no curve speeds)."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected m/s^2 or inf, got {text!r}") from None
    if not v > 0:
        raise argparse.ArgumentTypeError(f"expected a lateral acceleration > 0, got {text}")
    return v


def add_lateral_accel_arg(p) -> None:
    """``--lateral-accel A`` (``plan`` and ``simulate``): the turns' speed limit of the
    game (:mod:`planner.game.curves`)."""
    p.add_argument("--lateral-accel", type=lateral_accel, default=LATERAL_ACCEL_MPS2,
                   metavar="A", help="the most lateral acceleration a planned car takes a "
                   f"turn with, m/s^2 (default {LATERAL_ACCEL_MPS2:g}; inf: no curve limit)")


def add_calibration_arg(p) -> None:
    """``--calibration banded|online`` of the loop's predictions (``simulate`` and the
    experiments; :mod:`phmcts.wiring.online`)."""
    p.add_argument("--calibration", choices=LOOP_CALIBRATIONS, default="banded",
                   help="the predictions' covariances: the offline calibration as fitted, "
                        "or online (tracked from the recording's resolved predictions, "
                        "warmed up on the file before the start frame)")


def add_inference_args(p) -> None:
    """The inference's law source and the ego's belief (``experiment closed-loop`` and
    ``simulate``)."""
    add_law_source_args(p)
    from planner.inference.belief import BELIEFS
    p.add_argument("--belief", choices=BELIEFS, default="infer",
                   help="what the ego believes of the opponent's gamma: inferred online "
                        "(default), the truth (oracle) or one value held (fixed: the "
                        "prior's mean, 0.5, or --held-gamma); --law, --law-checkpoint and "
                        "--searches apply to infer only")
    p.add_argument("--held-gamma", type=float, metavar="G",
                   help="with --belief fixed: the gamma held (default the prior's mean)")


def add_driver_arg(p) -> None:
    """``--opponent-driver ph-mcts|idm|log`` (``simulate``, ``experiment
    inference-value``)."""
    p.add_argument("--opponent-driver", choices=DRIVERS, default="ph-mcts",
                   help="who drives the other car: PH-MCTS at its gamma (default), IDM "
                        "(follows and yields by the rules, no style), or the recorded "
                        "human replayed (the ego takes the other driver's place)")


def jerk_limit(text: str) -> float | None:
    """``--jerk-limit``: m/s^3 > 0, or ``none`` (None: no limit)."""
    if text.strip().lower() in ("none", "inf"):
        return None
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not (value > 0 and math.isfinite(value)):
        raise argparse.ArgumentTypeError(f"a jerk in m/s^3 > 0, or none, not {text!r}")
    return value


def add_jerk_arg(p) -> None:
    """``--jerk-limit J|none`` (``simulate``, ``experiment inference-value``): the ego's
    executor (:meth:`planner.loop.skeleton.LoopParts.executed`)."""
    p.add_argument("--jerk-limit", type=jerk_limit, default=None, metavar="J",
                   help="the ego's executor: its acceleration at most J m/s^3 of jerk from "
                        "the one it achieved, eased off before rest and its top speed "
                        "(default: none, the plan's first action as is)")


def add_law_source_args(p) -> None:
    """``--law``, ``--law-checkpoint`` and ``--searches``: where the inference's law of
    the opponent's first action comes from."""
    from planner.inference.inference import LAW_SOURCES
    p.add_argument("--law", choices=LAW_SOURCES, default="search",
                   help="inference: each candidate's law of the opponent's first action "
                        "from searches (default) or from the learned law (--law-checkpoint; "
                        "not yet the default: it holds the belief less often, docs/law.md)")
    p.add_argument("--law-checkpoint", metavar="PT",
                   help="the learned law (default: checkpoints/law_multi.pt)")
    add_searches_arg(p)


def add_searches_arg(p) -> None:
    """``--searches estimate|candidates``."""
    from planner.inference.inference import SEARCHES, InferenceConfig
    what = {"estimate": "one search at the estimate (default)",
            "candidates": "one per candidate (the belief sooner, at about 3 x the step)"}
    p.add_argument("--searches", choices=SEARCHES, default=InferenceConfig.searches,
                   help="inference, with --law search: " + "; ".join(f"{m}: {what[m]}"
                                                                      for m in SEARCHES))


def add_law_args(p) -> None:
    """The search law's ``--temperature``, ``--pool-width`` and ``--lapse`` (``experiment
    opponent-model``, which fits them; default: the mode's,
    :data:`planner.inference.inference.LAWS`)."""
    from planner.inference.inference import LAWS
    laws = "; ".join(f"{m}: {law.temperature:g}, {law.pool_width:g}, {law.lapse:g}"
                     for m, law in LAWS.items())
    p.add_argument("--temperature", type=float, metavar="T",
                   help="the loops' law: its rationality T (> 0). Defaults per --searches "
                        f"(T, H, E): {laws}")
    p.add_argument("--pool-width", type=float, metavar="H",
                   help="the loops' law: each candidate's law pooled over the searched "
                        "candidates within about H of its gamma (>= 0; 0: its own)")
    p.add_argument("--lapse", type=float, metavar="E",
                   help="the loops' law: the share of actions taken at random, in [0, 1)")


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
    """The :class:`planner.inference.InferenceConfig` of ``--law`` and ``--searches``
    (its fields :data:`INFERENCE_SWITCHES`)."""
    from planner.inference.inference import InferenceConfig
    if args.law == "learned" and args.searches != "estimate":
        raise DataError("--searches is a switch of --law search")
    if getattr(args, "law_checkpoint", None) and args.law != "learned":
        raise DataError("--law-checkpoint is the learned law's: give --law learned too")
    return from_flags(InferenceConfig, law=args.law, searches=args.searches)


def belief_of(args) -> dict:
    """``{"belief", "held_gamma"}`` for :class:`planner.loop.SimConfig` from ``--belief``
    and ``--held-gamma``; the inference's switches with a belief that infers nothing are
    bad input (exit 2), as is ``--held-gamma`` outside ``--belief fixed``."""
    mode, held = args.belief, args.held_gamma
    if mode != "infer" and (args.law != "search" or args.searches != "estimate"
                            or args.law_checkpoint):
        raise DataError(f"--law, --law-checkpoint and --searches are switches of --belief "
                        f"infer, not of --belief {mode}")
    if held is not None and mode != "fixed":
        raise DataError("--held-gamma is the value of --belief fixed")
    if held is not None and not (math.isfinite(held) and 0 <= held <= 1):
        raise DataError(f"--held-gamma must be in [0, 1], got {held}")
    return {"belief": mode, "held_gamma": held}


def loop_law(inference, checkpoint=None):
    """The learned law the loop needs for ``inference`` (an
    :class:`~planner.inference.InferenceConfig`), or None for the search law."""
    if inference.law != "learned":
        return None
    from .adapters import opponent_law
    return opponent_law(checkpoint)
