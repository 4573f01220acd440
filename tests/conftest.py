"""Shared fixtures. Real-data tests read ``INTERACTION_ROOT`` (CI sets it and fails when
the folder is missing); without it they are reported as skipped, never silently passed."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from data.synthetic import generate


@pytest.fixture(scope="session")
def interaction_root() -> Path:
    root = os.environ.get("INTERACTION_ROOT")
    if not root:
        pytest.skip("INTERACTION_ROOT is not set (real-data test)")
    path = Path(root).resolve()  # absolute: tests link files from temporary folders
    if not (path / "recorded_trackfiles").is_dir():
        pytest.fail(f"INTERACTION_ROOT={root} has no recorded_trackfiles/")
    return path


@pytest.fixture(scope="session")
def synthetic_scene():
    return generate(np.random.default_rng(0))


@pytest.fixture(scope="session")
def synthetic_root(tmp_path_factory, synthetic_scene) -> Path:
    root = tmp_path_factory.mktemp("synthetic")
    synthetic_scene.write(root)
    return root


def write_dataset(root: Path, seeds, val: int, config=None) -> Path:
    """A synthetic dataset in the release layout: one file per seed (``config``: a
    :class:`data.synthetic.SyntheticConfig`), file ``val`` listed as validation."""
    import shutil
    for seed in seeds:
        generate(np.random.default_rng(seed), config).write(root / f"s{seed}")
        src = root / f"s{seed}" / "recorded_trackfiles" / "SYN_Roundabout" / "vehicle_tracks_000.csv"
        dst = root / "recorded_trackfiles" / "SYN_Roundabout" / f"vehicle_tracks_{seed:03d}.csv"
        dst.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(src, dst)
    (root / "maps").mkdir()
    shutil.copy(root / f"s{seeds[0]}" / "maps" / "SYN_Roundabout.osm", root / "maps")
    (root / "recorded_trackfiles" / "validation-set-list_INTERACTION-dataset_v1.txt"
     ).write_text(f"SYN_Roundabout\nvehicle_tracks_{val:03d}\n")
    return root


@pytest.fixture(scope="session")
def synthetic_dataset(tmp_path_factory) -> Path:
    """Four synthetic files (seeds 0-3); file 003 is listed as validation."""
    return write_dataset(tmp_path_factory.mktemp("synthetic_dataset"), [0, 1, 2, 3], 3)


@pytest.fixture(scope="session")
def busy_dataset(tmp_path_factory) -> Path:
    """Two synthetic files with six background vehicles each (3 groups of three a file);
    file 001 is listed as validation."""
    from data.synthetic import SyntheticConfig
    return write_dataset(tmp_path_factory.mktemp("busy"), [0, 1], 1, SyntheticConfig(traffic=6))
