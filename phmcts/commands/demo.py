"""``phmcts demo``: the main job on the embedded default (the synthetic roundabout).

Needs no dataset. It generates the synthetic roundabout, writes it in the INTERACTION
release layout and loads it back through the same loaders as real data, mines the
interaction pair, predicts the opponent with the shipped ensemble (confidence ranges on
the plot), plans the pair with PH-MCTS (learned heuristic) and with general MCTS (each
plan scored by its value against the opponent's exact best response, beside the reward
its own tree found), runs
one closed loop (the ``both-egoistic`` setting on the contested variant of the
scene, learned heuristics, gamma inference), and writes the figures and an animation.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from data.dataset import Dataset
from data.maps import load_map
from data.mining import mine_pairs
from data.plotting import plot_map, plot_scene, save
from data.scene import build_scene
from data.synthetic import NAME, generate
from data.tracks import load_tracks
from planner.game.config import BELIEF_TOL, PlannerConfig
from planner.search.plan import plan
from planner.viz.plot import plot_search

from ..wiring import adapters, planning
from .loop_report import seconds
from ..wiring.sources import FileData

ITERATIONS = 30000  # per plan, also in the closed loop (its inference needs the full budget)
SETTING = "both-egoistic"


def _prediction_plot(scene, pred, ax=None):
    ax = plot_scene(scene, ax)
    for i in np.argsort(pred.probs)[::-1]:
        m = pred.modes[i]
        ax.plot(m[:, 0], m[:, 1], "-", color="darkorange", lw=1 + 4 * pred.probs[i],
                alpha=0.9, zorder=18)
        for t in range(4, pred.steps, 5):  # 90% ellipses every 0.5 s
            w, v = np.linalg.eigh(pred.covs[i, t])
            r = np.sqrt(4.605 * np.maximum(w, 0))
            a = np.linspace(0, 2 * np.pi, 40)
            e = m[t] + (v @ (r[:, None] * np.stack([np.cos(a), np.sin(a)]))).T
            ax.plot(e[:, 0], e[:, 1], color="darkorange", lw=0.6, alpha=0.6, zorder=18)
    ax.set_title(ax.get_title() + "\nlearned prediction: 6 modes (width = probability), "
                 "90% ellipses", fontsize=9)
    return ax


def _scene(seed: int):
    """``(FileData, pair, scene)`` of the synthetic roundabout (generator seed ``seed``),
    written in the release layout and read back through the real loaders."""
    with tempfile.TemporaryDirectory() as tmp:
        generate(np.random.default_rng(seed)).write(tmp)
        ds = Dataset.open(tmp)
        road_map = load_map(ds.map_path(NAME))
        tracks = load_tracks(ds.track_file(NAME, 0))
    pair = mine_pairs(tracks, 0, road_map)[0]
    return FileData(NAME, 0, tracks, road_map), pair, build_scene(tracks, pair, road_map,
                                                                  "auto")


def _plans(scene, pred, cfg, seed: int, out: Path, figures: list) -> dict:
    """``{name: (Plan, BestResponse)}`` for PH-MCTS (learned heuristic) and general
    MCTS at ``ITERATIONS``, each plan scored as the game scores it: the ego's reward when
    the opponent answers its planned accelerations with its exact best response."""
    gammas = (0.5, 0.5)
    ego, opp = planning.agents(scene, *gammas)
    ranges = planning.ranges_for(pred, opp, cfg)
    plan([ego, opp], cfg, "ph-mcts", ranges, "learned", 10, seed)  # load the compiled search
    results = {}
    for name, rg in (("ph-mcts", ranges), ("mcts", None)):
        res = plan([ego, opp], cfg, name, rg, "learned" if rg else "none", ITERATIONS, seed,
                   keep_tree=True)
        results[name] = (res, planning.game_value(res, scene, cfg, gammas))
        figures.append(str(save(plot_search(res.tree, res, rg, cfg).axes[0],
                                out / f"search_{name}.png")))
    return results


def _plan_lines(results: dict) -> list[str]:
    lines = [f"{k:8s} {ITERATIONS} iterations in {r.wall_time_s * 1000:.0f} ms: ego "
             f"{list(r.ego_actions)}, opponent {list(r.opponent_actions)}; value against "
             f"the best response {v.ego_value:.3f} (own-tree R {r.ego_reward:.3f}), max "
             f"depth {r.max_depth}, {'safe' if r.safe else 'UNSAFE'}"
             for k, (r, v) in results.items()]
    ph, mc = results["ph-mcts"][0], results["mcts"][0]
    return lines + [
        "  (value against the best response: the ego's reward when the opponent answers the "
        "ego's planned accelerations as well as it can, how the game scores a plan; "
        "own-tree R: the reward of the search's own joint plan, not comparable across "
        "methods)",
        f"first opponent layer: V_max/V_other {ph.visits_by_layer[1][0]}/"
        f"{ph.visits_by_layer[1][1]} with the heuristic, {mc.visits_by_layer[1][0]}/"
        f"{mc.visits_by_layer[1][1]} without"]


def run_demo(out: Path, seed: int = 0) -> dict:
    t0 = time.perf_counter()
    out.mkdir(parents=True, exist_ok=True)
    steps = tqdm(total=4, desc="demo", unit="step", disable=None)
    fd, pair, scene = _scene(seed)
    figures = [str(save(plot_map(fd.road_map), out / "map.png"))]
    steps.update()
    pred = adapters.learned_prediction(fd, scene)
    figures.append(str(save(_prediction_plot(scene, pred), out / "prediction.png")))
    steps.update()
    results = _plans(scene, pred, PlannerConfig(), seed, out, figures)
    steps.update()
    sim = _closed_loop(seed, out, figures)
    steps.update()
    steps.close()
    wall = time.perf_counter() - t0
    lines = [
        f"synthetic roundabout (seed {seed}): {len(fd.road_map.lanes)} lanelets, "
        f"{len(fd.tracks)} vehicles; pair: ego #{pair.ego_id} (leader, {scene.ego.v0:.1f} "
        f"m/s, {pair.ego_distance_m:.1f} m to the interaction point) vs opponent "
        f"#{pair.opponent_id} ({scene.opponent.v0:.1f} m/s, {pair.opponent_distance_m:.1f} m);"
        f" {pair.kind}, right of way by {pair.rule}",
        f"learned prediction of the opponent: most probable mode p = {pred.probs.max():.2f}, "
        f"end point {np.round(pred.most_likely()[-1], 1).tolist()}",
        *_plan_lines(results),
        f"closed loop on the contested scene ({SETTING}: gamma ego {sim.gamma_ego}, opponent "
        f"{sim.gamma_opponent}): {'COLLISION' if sim.collision else 'no collision'}, min distance "
        f"{sim.min_distance_m:.1f} m, first through: {sim.first_through}, gamma estimate "
        f"{sim.gamma_estimate[-1]:.2f} (within {BELIEF_TOL:g} from "
        f"{seconds(sim.converged_at_s())})",
        f"figures: {', '.join(figures)}  ({wall:.1f} s)"]
    return {"seed": seed, "pair": pair.to_json(), "figures": figures,
            "plans": {k: r.to_json() | v.to_json() for k, (r, v) in results.items()},
            "closed_loop": {"collision": sim.collision, "first_through": sim.first_through,
                            "min_distance_m": round(sim.min_distance_m, 3),
                            "setting": SETTING,
                            "gamma_estimate": round(float(sim.gamma_estimate[-1]), 4),
                            "converged_at_s": sim.converged_at_s()},
            "wall_time_s": round(wall, 3), "text": "\n".join(lines)}


def _closed_loop(seed: int, out: Path, figures: list):
    """The ``both-egoistic`` setting on the contested synthetic scene (generator seed
    ``seed``), where the styles, not the arrival order, decide who goes first, at the
    planners' full budget: with fewer iterations the inference's candidate searches
    cannot tell the gammas apart."""
    from planner.loop.closed_loop import PRESETS, SimConfig, simulate
    from planner.viz.sim_plot import animate, plot_closed_loop

    from ..wiring.sources import scene_of, synthetic_file
    fd = synthetic_file(seed, contested=True)
    scene = scene_of(fd, 0)
    ego, opp = planning.agents(scene, *PRESETS[SETTING])
    res = simulate(ego, opp, (scene.ego.s_ip, scene.opponent.s_ip), PlannerConfig(),
                   SimConfig(duration_s=6.0, iterations=ITERATIONS),
                   adapters.loop_heuristic("learned", fd, scene), seed)
    sizes = ((ego.length, ego.width), (opp.length, opp.width))
    figures.append(str(save(plot_closed_loop(res, sizes, fd.road_map).axes[0],
                            out / "closed_loop.png")))
    figures.append(str(animate(res, sizes, out / "closed_loop.gif", fd.road_map)))
    return res

