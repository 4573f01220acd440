"""``phmcts train-joint``: the learned joint predictor's head on the training files'
cases, over the shipped ensemble's frozen marginals (issue 47; :mod:`training.joint`)."""

from __future__ import annotations

import json
import sys
import time

from data.errors import DataError

DEFAULT_OUT = "checkpoints/joint_ft_ma.pt"


def add_train_joint(sub, positive_int, non_negative_int) -> None:
    p = sub.add_parser("train-joint", help="train the learned joint predictor (scene-level "
                       "modes over a case's agents) on the ensemble's frozen marginals")
    p.add_argument("--data-root", required=True, metavar="DIR")
    p.add_argument("--scenario", default="DR_USA_Roundabout_FT,DR_USA_Intersection_MA",
                   metavar="LIST", help="the scenarios whose training files it learns from")
    p.add_argument("--files", metavar="LIST",
                   help="with one scenario: the files it learns from, e.g. 1,2 (default: "
                   "its training split)")
    p.add_argument("--checkpoint", metavar="PATH", help="the ensemble (default: shipped)")
    p.add_argument("--init", metavar="PATH",
                   help="fine-tune this trained head (its configuration and readings; "
                   "--anchor-gain, --dropout and --no-context are then its own)")
    p.add_argument("--out", default=DEFAULT_OUT, metavar="PATH")
    p.add_argument("--epochs", type=positive_int, default=20)
    p.add_argument("--stride", type=positive_int, default=10, metavar="FRAMES")
    p.add_argument("--seed", type=non_negative_int, default=0)
    p.add_argument("--lr", type=float, default=5e-4, help="Adam's learning rate, annealed "
                   "to 0 over the epochs")
    p.add_argument("--anchor-gain", type=float, default=2.0, metavar="G",
                   help="how firmly a scene mode starts at the cover's choice (0: no anchor)")
    p.add_argument("--fde-weight", type=float, default=1.0, metavar="W",
                   help="the winning scene mode by ADE + W x FDE")
    p.add_argument("--final-weight", type=float, default=1.0, metavar="W",
                   help="the winner's regression: its ADE + W x its FDE")
    p.add_argument("--no-context", dest="context", action="store_false",
                   help="the head does not read the ensemble's encodings of each agent's "
                   "scene (its map and neighbours), as the designs before the shipped one")
    p.add_argument("--game-readings", action="store_true",
                   help="the head also reads the game's readings of every agent's modes "
                   "(unsafe encounters with the others' modes, egoism): the game taught "
                   "to the predictor")
    p.add_argument("--pair-readings", action="store_true",
                   help="the head also reads the game's unsafe mode pairs between every "
                   "two agents, as attention biases (who must yield to whom in which "
                   "modes)")
    p.add_argument("--dropout", type=float, default=0.1)
    p.add_argument("--weight-decay", type=float, default=0.01)
    p.add_argument("--json", action="store_true")
    p.set_defaults(run=cmd_train_joint)


def _items(args, scenarios) -> tuple[list, list, dict]:
    """``(train, dev, counts)``: every training file's cases, every tenth file's the dev
    share."""
    from tqdm import tqdm

    from data.dataset import Dataset
    from training.joint import file_items

    from ..wiring.adapters import DEFAULT_CHECKPOINT, predictor_for
    from ..wiring.multi_agent import game_readings
    from ..wiring.sources import load_file
    ds = Dataset.open(args.data_root)
    train, dev, counts = [], [], {}
    readings = None
    if args.game_readings or args.pair_readings:
        def readings(case, m):
            out = game_readings(case, m, args.pair_readings)
            return out if args.game_readings else {"pairs": out["pairs"]}
    for sc in scenarios:
        ds.check_scenario(sc)
        files = ds.split_files(sc, "train") if args.files is None else args.files
        for i, f in enumerate(tqdm(files, desc=sc, unit="file", disable=None,
                                   file=sys.stderr)):
            fd = load_file(args.data_root, sc, f)
            pred = predictor_for(str(args.checkpoint or DEFAULT_CHECKPOINT), fd.road_map)
            items = file_items(fd.tracks, f, pred, args.stride, readings)
            (dev if i % 10 == 9 else train).extend(items)
        counts[sc] = len(files)
    if not train:
        raise DataError(f"no training case in {', '.join(scenarios)}")
    return train, dev, counts


def _checked(args) -> tuple:
    """``(scenarios, train config, head to fine-tune or None)`` of the options, a bad one
    refused in one line before any case is cut."""
    from data.dataset import Dataset
    from data.outputs import check_file
    from models.joint_net import JointConfig, load_joint
    from training.joint import JointTrainConfig
    check_file(args.out, suffixes=(".pt",), what="checkpoint")
    scenarios = tuple(s.strip() for s in args.scenario.split(",") if s.strip())
    try:
        tc = JointTrainConfig(epochs=args.epochs, stride=args.stride, seed=args.seed,
                              lr=args.lr, fde_weight=args.fde_weight,
                              weight_decay=args.weight_decay, final_weight=args.final_weight)
        JointConfig(anchor_gain=args.anchor_gain, dropout=args.dropout)
    except ValueError as e:
        raise DataError(str(e)) from None
    if args.files is not None:
        args.files = Dataset.open(args.data_root).files_of_one(scenarios, args.files)
    init = None if args.init is None else load_joint(args.init)[0]
    if init is not None:
        if args.game_readings > (init.cfg.game > 0) or args.pair_readings > init.cfg.pairs:
            raise DataError(f"{args.init} does not read what --game-readings / "
                            "--pair-readings ask; its readings are its own")
        args.game_readings, args.pair_readings = init.cfg.game > 0, init.cfg.pairs
    return scenarios, tc, init


def cmd_train_joint(args) -> int:
    from models.joint_net import JointConfig, save_joint
    from training.joint import fit, n_parameters

    from ..wiring.provenance import environment
    scenarios, tc, init = _checked(args)
    t0 = time.perf_counter()
    train, dev, files = _items(args, scenarios)
    t_data = time.perf_counter() - t0
    cfg = init.cfg if init is not None else JointConfig(
        anchor_gain=args.anchor_gain, dropout=args.dropout,
        context=train[0]["ctx"].shape[-1] if args.context else 0,
        game=train[0]["game"].shape[-1] if args.game_readings else 0,
        pairs=args.pair_readings)

    def show(h):
        if not args.json:
            print(f"epoch {h['epoch']:>3}: loss {h['train_loss']:.4f}, dev minJointFDE "
                  f"{_metres(h['dev_minJointFDE'])}", file=sys.stderr)
    net, history = fit(train, dev, cfg, tc, show, init)
    wall = time.perf_counter() - t0
    meta = {"scenarios": scenarios, "training_files": files, "train_cases": len(train),
            "files": args.files, "init": args.init,
            "dev_cases": len(dev), "agents": int(sum(len(x["feat"]) for x in train)),
            "train_config": tc.__dict__, "trained_parameters": n_parameters(net),
            "ensemble": str(args.checkpoint or "shipped (checkpoints/ensemble_ft_ma.pt)"),
            "history": history, "data_s": round(t_data, 1), "wall_s": round(wall, 1),
            "environment": environment()}
    save_joint(args.out, cfg, net, meta)
    doc = {k: meta[k] for k in ("scenarios", "train_cases", "dev_cases", "agents",
                                "trained_parameters", "data_s", "wall_s")} | {
        "out": args.out, "final": history[-1]}
    print(json.dumps(doc) if args.json else
          f"wrote {args.out}: {doc['train_cases']} cases ({doc['agents']} agents), "
          f"{doc['trained_parameters']} parameters trained, {wall / 60:.1f} min; dev "
          f"minJointFDE {_metres(history[-1]['dev_minJointFDE'])}")
    return 0


def _metres(value) -> str:
    return "– (no dev case)" if value is None else f"{value:.3f} m"
