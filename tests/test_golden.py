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

import pytest

from phmcts.adapters import DEFAULT_CHECKPOINT
from phmcts.cli import main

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


def test_the_pair_closed_loop_is_todays(capsys):
    got = _run(capsys, ["simulate", "--synthetic", "--setting", "courteous-opponent",
                        "--duration", "3", "--checkpoint", FT_ONLY, "--json", *NO_CURVES])
    for key, want in GOLDEN["simulate"].items():
        if key != "made_by":
            assert got[key] == want, key
