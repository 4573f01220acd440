"""The ``phmcts`` command line: the composition root that wires data, models and planner.

The error taxonomy:

* **bad input** (a :class:`~data.errors.DataError`, or a file the OS refuses): exit 2
  and one line on stderr naming what is wrong, and where (file, line, field);
* **an internal error** (any other exception: a bug): exit 1 and one line saying so
  and where its traceback was written (``--debug`` prints the traceback instead);
* library warnings (numpy, torch, lanelet2) add no stderr lines unless ``--debug``.
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import sys
import tempfile
import time
import traceback
import warnings

from data.errors import DataError
from data.outputs import check_file, check_folder, made_folder

from ..wiring.vocabulary import non_negative_int, positive_int


class UsageError(DataError):
    """A bad command-line value."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line, exit 2 (argparse prints usage too)
        raise UsageError(f"{self.prog}: {message}")


class _Version(argparse.Action):
    """``--version``: the whole environment record (:mod:`phmcts.wiring.provenance`)."""

    def __call__(self, parser, namespace, values, option_string=None):
        from ..wiring.provenance import version_text
        print(version_text())
        raise _Shown


class _Shown(Exception):
    """Raised once ``--version`` has printed: :func:`main` returns 0."""


def _add_source(p: argparse.ArgumentParser, needs_root: bool) -> None:
    p.add_argument("--data-root", required=needs_root, metavar="DIR",
                   help="INTERACTION folder in the release layout")
    p.add_argument("--scenario", metavar="NAME", help="scenario name, e.g. DR_USA_Roundabout_FT")


def _scenes_args(sub) -> None:
    p = sub.add_parser("scenes", help="list the interaction pairs mined from track files")
    _add_source(p, needs_root=True)
    p.add_argument("--files", metavar="LIST", help="file indices, e.g. 0,3,5-7 (default: all)")
    p.add_argument("--ego-role", choices=("leader", "follower"), default="leader",
                   help="which vehicle of a pair is the ego (default: the leader)")
    p.add_argument("--agents", type=int, default=2, metavar="M",
                   help="2: the mined pairs; 3: the mined groups of three")
    p.add_argument("--kinds", metavar="LIST", default="cross,merge,diverge,follow",
                   help="the conflicts to list (default all: cross,merge,diverge,follow; "
                        "the --pair of show, plan and simulate counts all)")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(run=_cmd_scenes)


def _info_args(sub) -> None:
    p = sub.add_parser("info", help="what a dataset folder holds (loads every track file)")
    _add_source(p, needs_root=True)
    p.add_argument("--json", action="store_true")
    p.set_defaults(run=_cmd_info)


def _show_args(sub) -> None:
    p = sub.add_parser("show", help="plot one mined pair (map, boxes, paths, history, future)")
    _add_source(p, needs_root=False)
    p.add_argument("--file", type=non_negative_int, default=0, metavar="F")
    p.add_argument("--pair", type=non_negative_int, default=0, metavar="I",
                   help="index into the file's mined pairs (see `phmcts scenes`)")
    p.add_argument("--path-source", choices=("recorded", "map", "auto"), default="recorded")
    p.add_argument("--seed", type=non_negative_int, default=0,
                   help="synthetic scene seed (without --data-root)")
    p.add_argument("--out", required=True, metavar="PNG")
    p.set_defaults(run=_cmd_show)


def _synth_args(sub) -> None:
    p = sub.add_parser("synth", help="write the synthetic roundabout (or layouts of the "
                       "synthetic family) in the release layout")
    p.add_argument("--out", metavar="DIR")
    p.add_argument("--seed", type=non_negative_int, default=0,
                   help="the default scene's generator seed (without --layout)")
    p.add_argument("--layout", metavar="NAME[,NAME...]",
                   help="layouts of the synthetic family ('synthetic': all it trains on; "
                        "'all'), each a scenario of --files files")
    p.add_argument("--files", type=positive_int, default=24, metavar="N",
                   help="with --layout: files per layout (every fourth on the validation list)")
    p.add_argument("--list", action="store_true", help="list the layouts and exit")
    p.add_argument("--json", action="store_true")
    p.set_defaults(run=_cmd_synth)


def _demo_args(sub) -> None:
    p = sub.add_parser("demo", help="the main job on the embedded synthetic roundabout")
    p.add_argument("--out", default="phmcts-demo", metavar="DIR")
    p.add_argument("--seed", type=non_negative_int, default=0)
    p.add_argument("--json", action="store_true")
    p.set_defaults(run=_cmd_demo)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="phmcts", description="Prediction-heuristic game-tree MCTS "
                     "planning on INTERACTION roundabouts.")
    parser.add_argument("--debug", action="store_true",
                        help="print tracebacks and library warnings")
    parser.add_argument("--version", action=_Version, nargs=0,
                        help="print the version, the packages' versions and the CPU, and exit")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    for add in (_info_args, _scenes_args, _show_args, _synth_args, _demo_args):
        add(sub)
    from . import predict_cmds
    predict_cmds.add_train(sub, positive_int, non_negative_int)
    predict_cmds.add_evaluate(sub)
    from . import plan_cmds
    plan_cmds.add_plan(sub, positive_int, non_negative_int)
    plan_cmds.add_bench(sub, positive_int)
    plan_cmds.add_bench_predictor(sub, positive_int)
    from . import env_cmds
    env_cmds.add_bench_env(sub, positive_int)
    from . import sim_cmds
    sim_cmds.add_simulate(sub, positive_int, non_negative_int)
    sim_cmds.add_evaluate_joint(sub, positive_int, non_negative_int)
    from . import train_joint
    train_joint.add_train_joint(sub, positive_int, non_negative_int)
    from ..law import train_cmd
    train_cmd.add_train_law(sub, positive_int, non_negative_int)
    from ..law import evaluate_cmd
    evaluate_cmd.add_evaluate_law(sub, positive_int, non_negative_int)
    from ..experiments.cli import add_experiment
    add_experiment(sub, positive_int, non_negative_int)
    return parser


def _file_data(args):
    from ..wiring import sources
    if args.data_root is None:
        return sources.synthetic_file(args.seed)
    if not args.scenario:
        raise UsageError("--scenario is required with --data-root")
    return sources.load_file(args.data_root, args.scenario, args.file)


def _cmd_scenes(args) -> int:
    from tqdm import tqdm

    from data.dataset import Dataset

    from ..wiring import sources
    if not args.scenario:
        raise UsageError("--scenario is required")
    ds = Dataset.open(args.data_root)
    available = ds.track_files(args.scenario)
    files = ds.chosen_files(args.scenario, args.files) if args.files else list(available)
    if args.agents not in (2, 3):
        raise UsageError(f"--agents must be 2 (pairs) or 3 (groups), got {args.agents}")
    cfg = sources.mining_of(args.kinds, ego=args.ego_role)
    if args.agents == 3:
        return _print_groups(args, ds, files)
    pairs = []
    for f in tqdm(files, desc="mining", unit="file", disable=None, file=sys.stderr):
        pairs += sources.mined(sources.load_file(args.data_root, args.scenario, f), cfg)
    from data.rules import agreement
    rules = agreement(pairs)
    kinds = {k: sum(p.kind == k for p in pairs) for k in cfg.kinds}
    if args.json:
        print(json.dumps({"scenario": args.scenario, "rules": rules, "kinds": kinds, "pairs": [
            p.to_json() | {"recorded_first": p.recorded_first} for p in pairs]}))
        return 0
    print(f"{len(pairs)} pairs in {args.scenario} ({len(files)} files); the leader by rule "
          "(the recording agreeing): " + ", ".join(
              f"{k} {v['pairs']} ({v['recorded_agrees']:.0%})" for k, v in rules.items())
          + "; by kind: " + ", ".join(f"{k} {n}" for k, n in kinds.items()))
    print("ego_m / opp_m: metres from the start frame to the interaction point; ego_s / "
          "opp_s: seconds the recorded drivers then took to reach it")
    print(f"{'file':>4} {'ego':>5} {'opp':>5} {'frame':>6} {'leader':>8} {'kind':>7} "
          f"{'rule':>7} {'ego_m':>6} {'opp_m':>6} {'ego_s':>5} {'opp_s':>5}")
    for p in pairs:
        print(f"{p.file:>4} {p.ego_id:>5} {p.opponent_id:>5} {p.frame:>6} {p.leader:>8} "
              f"{p.kind:>7} {p.rule:>7} {p.ego_distance_m:6.1f} {p.opponent_distance_m:6.1f} "
              f"{p.ego_time_s:5.1f} {p.opponent_time_s:5.1f}")
    return 0


def _print_groups(args, ds, files) -> int:
    from tqdm import tqdm

    from ..wiring import group_planning, sources
    groups = []
    for f in tqdm(files, desc="mining", unit="file", disable=None, file=sys.stderr):
        groups += group_planning.groups_of(sources.load_file(args.data_root, args.scenario, f))
    if args.json:
        print(json.dumps({"scenario": args.scenario, "groups": [g.to_json() for g in groups]}))
        return 0
    chains = sum(g.shape == "chain" for g in groups)
    print(f"{len(groups)} groups of three in {args.scenario} ({len(files)} files; "
          f"{chains} chains, {len(groups) - chains} triangles)")
    print(f"{'file':>4} {'agents (right-of-way order)':>28} {'frame':>6} {'shape':>8}  links")
    for g in groups:
        links = ", ".join(f"{a}>{b} {k} ({r})" for a, b, k, r in g.links)
        print(f"{g.file:>4} {' '.join(map(str, g.agent_ids)):>28} {g.frame:>6} "
              f"{g.shape:>8}  {links}")
    return 0


def _cmd_info(args) -> int:
    from tqdm import tqdm

    from data.dataset import Dataset, format_file_list
    from data.tracks import load_tracks
    ds = Dataset.open(args.data_root)
    names = [ds.check_scenario(args.scenario)] if args.scenario else ds.scenarios()
    rows = []
    for name in names:
        t0 = time.perf_counter()
        files = ds.track_files(name)
        tables = [load_tracks(p) for p in tqdm(files.values(), desc=name, unit="file",
                                               disable=None, file=sys.stderr)]
        frames = sum(t.n_rows for t in tables)
        map_error = _map_error(ds.map_path(name))
        rows.append({"scenario": name, "files": len(files), "vehicles": sum(map(len, tables)),
                     "rows": frames, "val_files": format_file_list(ds.validation_files(name)),
                     "map": ds.map_path(name) is not None and map_error is None,
                     "map_error": map_error, "load_s": round(time.perf_counter() - t0, 3)})
    if args.json:
        print(json.dumps({"data_root": str(args.data_root), "scenarios": rows}))
        return 0
    for r in rows:
        where = "yes" if r["map"] else (f"unreadable ({r['map_error']})" if r["map_error"]
                                        else "no")
        print(f"{r['scenario']}: {r['files']} files, {r['vehicles']} vehicles, {r['rows']} rows,"
              f" map {where}, validation files {r['val_files']}; "
              f"loaded and validated in {r['load_s']:.2f} s")
    return 0


def _map_error(path) -> str | None:
    """Why the map at ``path`` does not load (None: it loads, or there is none): ``info``
    reads it as the other commands would, so a truncated map is not reported as there."""
    if path is None:
        return None
    from data.maps import load_map
    try:
        load_map(path)
    except DataError as e:
        return str(e)[:200]
    return None


def _cmd_show(args) -> int:
    from data.plotting import plot_scene, save

    from ..wiring import sources
    check_file(args.out, what="figure")
    fd = _file_data(args)
    scene = sources.scene_of(fd, args.pair, path_source=args.path_source)
    out = save(plot_scene(scene), args.out)
    print(f"wrote {out}")
    return 0


def _cmd_synth(args) -> int:
    import numpy as np

    from data.synth_layouts import HELD_OUT, LAYOUTS, describe, write_layouts
    from data.synthetic import generate
    if args.list:
        rows = [{"layout": n, "held_out": n in HELD_OUT, "geometry": describe(n)}
                for n in LAYOUTS]
        print(json.dumps(rows) if args.json else "\n".join(
            f"{r['layout']:24s} {r['geometry']}{'  (held out)' if r['held_out'] else ''}"
            for r in rows))
        return 0
    if not args.out:
        raise UsageError("--out is required (unless --list)")
    names = None
    if args.layout:
        from ..wiring.synth_sources import parse_scenarios
        names = list(LAYOUTS) if args.layout == "all" else parse_scenarios(args.layout)
        from data.synth_layouts import check_layouts
        check_layouts(names)
    check_folder(args.out)
    with made_folder(args.out):
        written = (write_layouts(args.out, names, args.files) if names else
                   [generate(np.random.default_rng(args.seed)).write(args.out)])
    doc = {"out": str(args.out), "files": [str(p) for p in written],
           "scenarios": list(names or ["SYN_Roundabout"])}
    print(json.dumps(doc) if args.json else
          f"wrote {len(written)} track file(s) of {', '.join(doc['scenarios'])} and their "
          f"map(s) under {args.out}")
    return 0


def _cmd_demo(args) -> int:
    from .demo import run_demo
    check_folder(args.out)
    with made_folder(args.out) as out:
        summary = run_demo(out, args.seed)
    print(json.dumps(summary, indent=2) if args.json else summary["text"])
    return 0


def _internal_error(e: BaseException, debug: bool) -> int:
    """Exit 1: one line saying it is a bug and where its traceback went."""
    text = "".join(traceback.format_exception(e))
    if debug:
        print(text, file=sys.stderr, end="")
        print(f"phmcts: internal error (a bug): {type(e).__name__}", file=sys.stderr)
        return 1
    try:
        fd, path = tempfile.mkstemp(prefix="phmcts-traceback-", suffix=".txt")
        with os.fdopen(fd, "w") as f:
            f.write(text)
        where = f"traceback in {path}"
    except OSError:
        where = "run with --debug for the traceback"
    first = str(e).splitlines()[0] if str(e) else ""
    print(f"phmcts: internal error (a bug, please report it): {type(e).__name__}"
          f"{': ' + first[:200] if first else ''}; {where}", file=sys.stderr)
    return 1


def _no_empty_values(argv: list[str]) -> None:
    """No argument may be empty (``--plot ""``, ``--files=``): an empty path or list is
    never what was meant, and read as "none" or "all" it would run the wrong job."""
    for i, a in enumerate(argv):
        if a == "" or (a.startswith("--") and a.endswith("=")):
            flag = a.rstrip("=") or (argv[i - 1] if i and argv[i - 1].startswith("--")
                                     else f"argument {i + 1}")
            raise DataError(f"{flag} is empty: give a value")


def matplotlib_home() -> None:
    """Points matplotlib at a temporary config folder when its own cannot be written (a
    read-only home), before it is imported: it would otherwise print two warning lines
    on stderr, breaking the one-line error."""
    if os.environ.get("MPLCONFIGDIR"):
        return
    base = os.environ.get("XDG_CONFIG_HOME") or os.path.join(os.path.expanduser("~"),
                                                             ".config")
    folder = os.path.join(base, "matplotlib")
    try:
        os.makedirs(folder, exist_ok=True)
        writable = os.access(folder, os.W_OK)
    except OSError:
        writable = False
    if not writable:
        os.environ["MPLCONFIGDIR"] = tempfile.mkdtemp(prefix="phmcts-mpl-")


def main(argv: list[str] | None = None) -> int:
    t0 = time.perf_counter()
    matplotlib_home()
    argv = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in argv  # accepted anywhere on the line
    argv = [a for a in argv if a != "--debug"]
    with warnings.catch_warnings():
        if not debug:
            warnings.simplefilter("ignore")
        try:
            _no_empty_values(argv)
            args = build_parser().parse_args(argv)
            args.command_line = "phmcts " + " ".join(shlex.quote(a) for a in argv)
            return args.run(args)
        except (DataError, FileNotFoundError, PermissionError, IsADirectoryError,
                NotADirectoryError, FileExistsError) as e:
            msg = str(e) if isinstance(e, DataError) else f"{e.strerror}: {e.filename}"
            print(f"phmcts: error: {msg}", file=sys.stderr)
            return 2
        except _Shown:
            return 0
        except BrokenPipeError:  # e.g. `phmcts scenes ... | head`
            sys.stdout = open(os.devnull, "w")
            return 0
        except OSError as e:  # a write that failed: a full disk, a name too long
            where = e.filename or "standard output"
            print(f"phmcts: error: {e.strerror or e}: {where}", file=sys.stderr)
            return 2
        except KeyboardInterrupt:
            print(f"phmcts: interrupted after {time.perf_counter() - t0:.1f} s",
                  file=sys.stderr)
            return 130
        except Exception as e:  # anything else is a bug
            return _internal_error(e, debug)


if __name__ == "__main__":
    sys.exit(main())
