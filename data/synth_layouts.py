"""The synthetic family: named roundabouts and junctions of other radii, arms and angles.

Each layout is a scenario in the release layout, its files one scene each (a pair that
must settle who goes first), so that every command that reads a dataset folder reads
these too: ``phmcts synth --layout NAME --files N --out DIR`` writes them, and the
law's training and scoring (``train-law`` / ``evaluate-law --scenario NAME``) write the
ones they are named in their own folder. File ``i`` of layout ``L`` is drawn from
``default_rng([crc32(L), i])``: the same scene on every machine and in every folder.
Every fourth file (3, 7, 11, ...) is on the folder's validation list, the others train.

The gap at the conflict point is drawn from :data:`GAP_S` (0.6-1.4 s, against the
default scene's 1.5-2.5 s), so that most files hold a contested start. The default
scene's geometry (``SYN_Roundabout_R20_A4``: the roundabout ``phmcts demo`` runs, whose
``phmcts synth`` scenario keeps its name ``SYN_Roundabout``) and ``SYN_Junction_X120``
are :data:`HELD_OUT`: never trained on, scored only, so that a law trained on the family
is also judged on a roundabout and a junction it never saw. The names are the
generator's: a layout's name never reads a dataset folder.
"""

from __future__ import annotations

import zlib
from pathlib import Path

import numpy as np

from .dataset import VAL_LIST_NAME, parse_validation_list
from .errors import DataError
from .outputs import write_text
from .synth_common import SyntheticScene
from .synth_junction import JunctionConfig
from .synth_junction import generate as generate_junction
from .synthetic import SyntheticConfig
from .synthetic import generate as generate_roundabout

GAP_S = (0.6, 1.4)
LAYOUTS: dict[str, SyntheticConfig | JunctionConfig] = {
    "SYN_Roundabout_R20_A4": SyntheticConfig(gap_s=GAP_S),  # the default scene's geometry
    "SYN_Roundabout_R14_A3": SyntheticConfig(
        ring_radius_m=14.0, arms=3, junction_deg=30.0, gap_s=GAP_S,
        circulating_speed_mps=(4.5, 6.0), entering_speed_mps=(5.5, 7.0)),
    "SYN_Roundabout_R30_A5": SyntheticConfig(
        ring_radius_m=30.0, arms=5, junction_deg=15.0, gap_s=GAP_S,
        circulating_speed_mps=(7.0, 9.0), entering_speed_mps=(8.0, 10.0)),
    "SYN_Roundabout_R24_A4S": SyntheticConfig(
        ring_radius_m=24.0, arm_angles_deg=(0.0, 70.0, 180.0, 250.0), junction_deg=20.0,
        gap_s=GAP_S, circulating_speed_mps=(6.0, 8.0), entering_speed_mps=(7.0, 9.0)),
    "SYN_Junction_X90": JunctionConfig(crossing_deg=90.0, gap_s=GAP_S),
    "SYN_Junction_X60": JunctionConfig(crossing_deg=60.0, gap_s=GAP_S),
    "SYN_Junction_M90": JunctionConfig(crossing_deg=90.0, movement="right", gap_s=GAP_S,
                                       minor_speed_mps=(4.0, 6.0)),
    "SYN_Junction_X120": JunctionConfig(crossing_deg=120.0, gap_s=GAP_S),
}
HELD_OUT = ("SYN_Roundabout_R20_A4", "SYN_Junction_X120")
TRAINING = tuple(n for n in LAYOUTS if n not in HELD_OUT)
VAL_EVERY = 4  # files 3, 7, 11, ... validate


def check_layouts(names) -> tuple[str, ...]:
    """The names, each a layout of :data:`LAYOUTS` (one line naming a bad one otherwise)."""
    names = tuple(names)
    bad = [n for n in names if n not in LAYOUTS]
    if bad or not names:
        raise DataError(f"unknown synthetic layout {', '.join(bad) or 'none given'} "
                        f"(layouts: {', '.join(LAYOUTS)})")
    return names


def scene(name: str, file: int) -> SyntheticScene:
    """File ``file`` of layout ``name`` (see the module docstring)."""
    cfg = LAYOUTS[check_layouts([name])[0]]
    rng = np.random.default_rng([zlib.crc32(name.encode()), file])
    if isinstance(cfg, JunctionConfig):
        return generate_junction(rng, cfg, name)
    return generate_roundabout(rng, cfg, name)


def is_validation(file: int) -> bool:
    return file % VAL_EVERY == VAL_EVERY - 1


def write_layouts(root: str | Path, names, files: int) -> list[Path]:
    """Writes files ``0 .. files - 1`` of each layout under ``root`` and merges them into
    the folder's validation list; returns the track files written. Files already there
    are kept (they are the same scenes)."""
    root, out = Path(root), []
    for name in check_layouts(names):
        for f in range(files):
            csv = root / "recorded_trackfiles" / name / f"vehicle_tracks_{f:03d}.csv"
            out.append(csv if csv.exists() else scene(name, f).write(root, f))
    listing = root / "recorded_trackfiles" / VAL_LIST_NAME
    val = parse_validation_list(listing) if listing.exists() else {}
    for name in names:
        val[name] = val.get(name, set()) | {f for f in range(files) if is_validation(f)}
    write_text(listing, "\n\n".join(
        "\n".join([s] + [f"vehicle_tracks_{i:03d}" for i in sorted(ix)])
        for s, ix in sorted(val.items())) + "\n")
    return out


def describe(name: str) -> str:
    """One line of the layout's geometry, e.g. ``roundabout r 14 m, 3 arms at 0/120/240
    deg`` or ``junction crossed at 60 deg, straight``."""
    cfg = LAYOUTS[check_layouts([name])[0]]
    if isinstance(cfg, JunctionConfig):
        return (f"junction crossed at {cfg.crossing_deg:g} deg, the minor car "
                f"{'turning right (a merge)' if cfg.movement == 'right' else 'straight across'}")
    angles = "/".join(f"{np.degrees(a):.0f}" for a in cfg.angles_rad())
    return f"roundabout r {cfg.ring_radius_m:g} m, {cfg.arms} arms at {angles} deg"
