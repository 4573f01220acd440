"""Scenarios by name: the dataset's, or layouts of the synthetic family written on demand.

``train-law`` and ``evaluate-law`` take scenario names of both kinds; a name of
:data:`data.synth_layouts.LAYOUTS` (or ``synthetic``: every layout the family trains on,
:data:`data.synth_layouts.TRAINING`) needs no dataset: its :data:`FILES` files are
written into a folder of the run's (the same scenes wherever they are written), and
the scenario is read from there like any other.
"""

from __future__ import annotations

from pathlib import Path

from data.dataset import Dataset
from data.errors import DataError
from data.synth_layouts import LAYOUTS, TRAINING, write_layouts

FILES = 48  # per layout: 36 training files, 12 validation files (every fourth)
ALL_TRAINING = "synthetic"


def parse_scenarios(text: str) -> tuple[str, ...]:
    """A comma list of scenario names, ``synthetic`` expanded; duplicates dropped."""
    out: list[str] = []
    for name in (t.strip() for t in text.split(",")):
        for n in (TRAINING if name == ALL_TRAINING else (name,)):
            if n and n not in out:
                out.append(n)
    if not out:
        raise DataError("--scenario: no scenario named")
    return tuple(out)


def check_sources(data_root: str | None, scenarios: tuple[str, ...]) -> None:
    """Every dataset scenario is in ``data_root`` (which they need), before any work."""
    real = [s for s in scenarios if s not in LAYOUTS]
    if real and not data_root:
        raise DataError(f"--data-root is required for {real[0]} (or set INTERACTION_ROOT); "
                        f"the synthetic layouts ({', '.join(LAYOUTS)}) need none")
    if real:
        ds = Dataset.open(data_root)
        for s in real:
            ds.check_scenario(s)


def roots_of(data_root: str | None, scenarios: tuple[str, ...], folder: str | Path
             ) -> list[tuple[str, str]]:
    """``[(root, scenario)]``: the synthetic ones written under ``folder`` first."""
    check_sources(data_root, scenarios)
    syn = [s for s in scenarios if s in LAYOUTS]
    if syn:
        write_layouts(folder, syn, FILES)
    return [(str(folder) if s in LAYOUTS else str(data_root), s) for s in scenarios]
