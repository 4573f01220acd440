"""A third design for issue 28's gamma: the gamma pair learned offline from the
situation at the start frame (labels from the recorded futures of training pairs only).

Usage (from the repository root)::

    .venv/bin/python docs/results/gamma_learned.py DATA_ROOT SCENARIO TRAIN_PAIRS VAL_PAIRS

For the first ``TRAIN_PAIRS`` crossing and merging pairs of the training files and the
first ``VAL_PAIRS`` of the validation files: features known at the start frame (both
speeds, distances to the interaction point, the times to reach it at the present speed,
their difference, the share of the predictor's mode pairs that collide, the spread and
the expected value of each driver's mode egoism, merge or cross) and the game's
minJointFDE6 at each gamma pair of the grid 0, 0.25, .., 1
(:func:`planner.joint.joint_modes`). A ridge regression (standardised features, an
intercept) predicts each gamma pair's minJointFDE6 minus 0.5 / 0.5's; the pick is the
pair predicted lowest where that is below ``-margin``, else 0.5 / 0.5. The ridge weight
and the margin are chosen by 5-fold cross-validation on the training pairs; the model
refitted on all of them is then scored once on the validation pairs.

Prints one JSON document: the cross-validated and validation gains against 0.5 / 0.5
(means with 95% intervals; negative is better) and how often each pair was picked.
"""

import itertools
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

GRID = (0.0, 0.25, 0.5, 0.75, 1.0)
CENTRE = 12  # 0.5 / 0.5 in the 5 x 5 grid
LAMBDAS = (1.0, 10.0, 100.0, 1000.0)
MARGINS = (0.0, 0.01, 0.02, 0.05)


def _table(root, scenario, split, n):
    """``(X [P, F], Y [P, G])``: features and each gamma pair's minJointFDE6."""
    from gamma_value import grid_fde, scenes
    from phmcts.wiring import joint_eval as je
    from planner.game.config import PlannerConfig
    from planner.joint.modes import mode_scores
    cfg, grid = PlannerConfig(), list(itertools.product(GRID, GRID))
    X, Y = [], []
    for pair, fd, scene in scenes(root, scenario, split, n):
        w = je.pair_window(fd, scene)
        if w is None:
            continue
        sc = mode_scores(*w.preds, w.now, cfg)
        v = w.now.v0
        d = np.array([pair.ego_distance_m, pair.opponent_distance_m])
        tta = d / np.maximum(v, 0.5)
        X.append([v[0], v[1], d[0], d[1], tta[0] - tta[1], abs(tta[0] - tta[1]),
                  sc.safe.mean(), np.ptp(sc.eg_l), np.ptp(sc.eg_f), sc.eg_l @ sc.p_l,
                  sc.eg_f @ sc.p_f, float(pair.kind == "merge")])
        Y.append([grid_fde(w, g) for g in grid])
    return np.array(X), np.array(Y)


def _fit(X, R, lam):
    mu, sd = X.mean(0), X.std(0) + 1e-9
    Z = np.c_[np.ones(len(X)), (X - mu) / sd]
    W = np.linalg.solve(Z.T @ Z + lam * np.diag([0.0] + [1.0] * X.shape[1]), Z.T @ R)
    return lambda Xn: np.c_[np.ones(len(Xn)), (Xn - mu) / sd] @ W


def _pick(pred, margin):
    j = pred.argmin(1)
    j[pred.min(1) > -margin] = CENTRE
    return j


def main(root: str, scenario: str, n_train: int, n_val: int) -> None:
    from phmcts.experiments.common import mean_ci
    t0 = time.perf_counter()
    X, Y = _table(root, scenario, "train", n_train)
    R = Y - Y[:, [CENTRE]]
    folds = np.random.default_rng(0).integers(0, 5, len(X))
    cv = {}
    for lam, margin in itertools.product(LAMBDAS, MARGINS):
        gain = np.zeros(len(X))
        for k in range(5):
            out = folds == k
            j = _pick(_fit(X[~out], R[~out], lam)(X[out]), margin)
            gain[out] = R[out][np.arange(out.sum()), j]
        cv[(lam, margin)] = mean_ci(gain)
    lam, margin = min(cv, key=lambda key: cv[key]["mean"])
    Xv, Yv = _table(root, scenario, "val", n_val)
    Rv = Yv - Yv[:, [CENTRE]]
    j = _pick(_fit(X, R, lam)(Xv), margin)
    grid = list(itertools.product(GRID, GRID))
    print(json.dumps({
        "scenario": scenario, "train_windows": len(X), "val_windows": len(Xv),
        "chosen": {"ridge": lam, "margin": margin}, "cv_gain": cv[(lam, margin)],
        "val_gain": mean_ci(Rv[np.arange(len(Rv)), j]),
        "val_picks": {f"{a}/{b}": int((j == i).sum()) for i, (a, b) in enumerate(grid)},
        "wall_s": round(time.perf_counter() - t0, 1)}))


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4]))
