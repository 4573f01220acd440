"""Golden plans of the game at M = 2 (issue 32): the one engine of M agents plans the
pair as the pair's own engine did, on fixed seeds.

``tests/golden/m2.json`` was written by ``phmcts plan`` / ``phmcts simulate`` on the
embedded synthetic scene at b71ac2c, the last commit with the pair's own kernel (its
``made_by`` fields name the commands), with the predictor of the time,
``checkpoints/ensemble_ft.pt``, which the learned plans here still use. IBR's ``nodes`` and ``max_depth`` are left out:
the pair's IBR counted only the opponent's searches there, the one engine counts every
search. The golden plans predate the turns' speed limit (:mod:`planner.game.curves`), so
they are planned with it lifted (``--lateral-accel inf``); tests/test_curves.py holds it."""

import json
from pathlib import Path

import numpy as np
import pytest

from phmcts.wiring.adapters import DEFAULT_CHECKPOINT
from phmcts.commands.cli import main

NO_CURVES = ("--lateral-accel", "inf")
FT_ONLY = str(DEFAULT_CHECKPOINT.parent / "ensemble_ft.pt")

GOLDEN = json.loads((Path(__file__).parent / "golden" / "m2.json").read_text())


def _run(capsys, argv) -> dict:
    assert main(argv) == 0
    return json.loads(capsys.readouterr().out)


@pytest.mark.parametrize("name", sorted(GOLDEN["plans"]))
def test_pair_plans_are_todays(name, capsys):
    method, *rest = name.rsplit("_", 1)[0].split("/")
    seed = name.rsplit("_", 1)[1]
    argv = ["plan", "--method", method, "--iterations", "3000", "--seed", seed, "--json",
            *NO_CURVES]
    if rest:
        argv += ["--heuristic", rest[0], "--checkpoint", FT_ONLY]
    if rest[1:]:
        argv += ["--range-space", rest[1]]
    got = _run(capsys, argv)
    for key, want in GOLDEN["plans"][name].items():
        assert got[key] == want, key


# The closed loop is not bit-reproducible across CPUs (issue 45), the plans are: thirty
# searches and inferences in a row turn a last-bit difference into another near-tied
# action somewhere. Measured, the golden loop on one AMD EPYC (AVX-512) under six CPU
# settings (host; numba kernels at NUMBA_CPU_NAME=generic; numpy at its baseline,
# NPY_DISABLE_CPU_FEATURES="X86_V3 X86_V4 AVX512_ICL"; torch at ATEN_CPU_CAPABILITY=default;
# both and all three), and with the oldest versions the dependency ranges allow (numpy
# 1.26.4, scipy 1.11.4, pandas 2.1.4, numba 0.59.1, llvmlite 0.42.0, matplotlib 3.8.4,
# lanelet2 1.2.1; host CPU and baseline): the gamma trace at most 0.029 from the golden
# one at any step, the minimum distance 5.523-5.604 m (golden 5.588), who passed first
# and the collision the same. Then the predictor's forward pass was rewritten into the
# same function up to rounding (one query's attention without projecting every token;
# models.net.attend_one): under the host and the baseline settings again the trace at
# most 0.041 from the golden one, the distance 5.457 (host) and 5.658 m (torch at
# ATEN_CPU_CAPABILITY=default), the discrete outcomes the same. The tolerances are twice
# the largest deviation: a change of the game, the inference or the predictor moves the
# loop by more (measured: the learned law instead of the search law 0.25 in the trace,
# the FT + MA ensemble instead of the FT one 0.32 and the distance to 5.03 m).
GAMMA_TOL, DISTANCE_TOL_M = 0.08, 0.26


def test_the_pair_closed_loop_is_todays(capsys):
    got = _run(capsys, ["simulate", "--synthetic", "--setting", "courteous-opponent",
                        "--duration", "3", "--checkpoint", FT_ONLY, "--json", *NO_CURVES])
    want = GOLDEN["simulate"]
    assert got["first_through"] == want["first_through"]
    assert got["collision"] == want["collision"]
    assert got["min_distance_m"] == pytest.approx(want["min_distance_m"], abs=DISTANCE_TOL_M)
    times, gammas = np.array(got["gamma_estimate"]).T
    want_times, want_gammas = np.array(want["gamma_estimate"]).T
    np.testing.assert_array_equal(times, want_times)
    np.testing.assert_allclose(gammas, want_gammas, rtol=0, atol=GAMMA_TOL)
