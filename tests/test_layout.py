"""The planner's rooms: few files at the top, every room's public API resolves, each
room imports alone in a fresh process (no cycle through the rooms' ``__init__``)."""

from __future__ import annotations

import importlib
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
ROOMS = ("game", "search", "values", "inference", "loop", "viz")


def test_the_planner_is_rooms_with_few_files_at_the_top():
    top = [p.name for p in (ROOT / "planner").iterdir() if p.suffix == ".py"]
    assert len(top) <= 8, top
    rooms = sorted(p.name for p in (ROOT / "planner").iterdir()
                   if p.is_dir() and (p / "__init__.py").exists())
    assert rooms == sorted(ROOMS)


@pytest.mark.parametrize("room", ROOMS)
def test_every_room_names_a_public_api_that_resolves(room):
    mod = importlib.import_module(f"planner.{room}")
    assert mod.__doc__ and len(mod.__all__) >= 2
    for name in mod.__all__:
        assert getattr(mod, name) is not None
    with pytest.raises(AttributeError):
        getattr(mod, "no_such_name")


def test_each_room_imports_alone_in_a_fresh_process():
    def resolve(room: str) -> str:
        return (f"m = importlib.import_module('planner.{room}'); "
                "[getattr(m, n) for n in m.__all__]")
    for first in ROOMS:  # each room's API resolved first, so no import order hides a cycle
        order = (first, *[r for r in ROOMS if r != first])
        code = "; ".join(["import importlib"] + [resolve(r) for r in order])
        out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                             text=True)
        assert out.returncode == 0, out.stderr[-1500:]
