"""Recorded traffic around the pair: the obstacle contract, the kernel's check and its
culling, plans and closed loops amid traffic (issue 15, item 1 and 5)."""

from dataclasses import replace

import numpy as np
import pytest

from data.errors import DataError
from data.scene import build_scene
from data.synthetic import SyntheticConfig, generate
from data.traffic import Obstacle, log_obstacles, obstacles_from_prediction, traffic_tracks
from planner.game.config import PlannerConfig
from planner.game.game import game_arrays
from planner.search.plan import plan
from planner.game.safety import boxes_overlap, traffic_clear
from phmcts.wiring import planning, sources



def traffic_safe(g, agent, t, s, v, a, dt, substeps):
    """Planned agent ``agent`` of the game ``g`` clear of its traffic over step ``t``."""
    return traffic_clear(g, agent, t, (s, v, a), dt, substeps)

def _traffic_scene(n=10, seed=0):
    gen = generate(np.random.default_rng(seed), SyntheticConfig(traffic=n))
    fd = sources.FileData("synthetic", 0, gen.tracks(), gen.road_map)
    pair = next(p for p in sources.mined(fd) if {p.ego_id, p.opponent_id} == {1, 2})
    return fd, build_scene(fd.tracks, pair, fd.road_map)


def _standing(xy, heading, vid=99, length=4.5, width=1.8, steps=40, t0=0.0):
    xy = np.repeat(np.asarray(xy, float)[None], steps, 0)
    return Obstacle(xy, np.full(steps, heading), np.ones(steps, bool), length, width, 0.1,
                    t0, vid)


def test_obstacle_validates_and_interpolates():
    with pytest.raises(DataError):
        Obstacle(np.zeros((3, 3)), np.zeros(3), np.ones(3, bool), 4, 2, 0.1, 0, 1)
    with pytest.raises(DataError):
        Obstacle(np.zeros((3, 2)), np.zeros(3), np.ones(3, bool), -4, 2, 0.1, 0, 1)
    xy = np.array([[0.0, 0.0], [1.0, 0.0], [np.nan, np.nan]])
    ob = Obstacle(xy, np.zeros(3), np.array([True, True, False]), 4, 2, 0.1, 5.0, 1)
    p, _, ok = ob.at(np.array([5.05, 5.1, 5.15, 4.0, 6.0]))
    assert ok.tolist() == [True, True, False, False, False]
    assert p[0, 0] == pytest.approx(0.5) and p[1, 0] == pytest.approx(1.0)


def test_synthetic_traffic_keeps_the_pair_and_is_the_scenes_traffic():
    plain = generate(np.random.default_rng(3)).tracks()
    busy = generate(np.random.default_rng(3), SyntheticConfig(traffic=6)).tracks()
    for tid in (1, 2):
        a, b = plain.by_id(tid), busy.by_id(tid)
        assert np.array_equal(a.xy, b.xy) and np.array_equal(a.frames, b.frames)
    fd, scene = _traffic_scene(6, seed=3)
    ids = {t.track_id for t in scene.traffic}
    assert {1, 2}.isdisjoint(ids) and ids <= set(range(3, 9)) and len(ids) >= 4
    now = [t.track_id for t in traffic_tracks(fd.tracks, (1, 2), scene.pair.frame, 0)]
    assert now == [t.track_id for t in scene.traffic
                   if t.first_frame <= scene.pair.frame <= t.last_frame]
    obs = log_obstacles(scene.traffic, scene.pair.frame, 30)
    tr = next(t for t in scene.traffic if t.first_frame <= scene.pair.frame)
    ob = next(o for o in obs if o.vehicle_id == tr.track_id)
    assert np.allclose(ob.xy[0], tr.xy[tr.index(scene.pair.frame)])


def test_predicted_modes_become_obstacles():
    from data.prediction import Prediction
    modes = np.stack([np.cumsum(np.full((30, 2), [0.5, 0.0]), 0)] * 4)
    pred = Prediction(modes, np.array([0.6, 0.3, 0.07, 0.03]),
                      np.broadcast_to(np.eye(2), (4, 30, 2, 2)), 0.1, 2.0, 7)
    obs = obstacles_from_prediction(pred, np.zeros(2), 0.0, 4.5, 1.8)
    assert [o.prob for o in obs] == [0.6, 0.3]  # below 0.1 dropped
    assert obs[0].xy.shape == (31, 2) and np.allclose(obs[0].xy[0], 0)
    assert np.allclose(obs[0].heading, 0.0)


def _blocked(gap_m=12.0):
    """The synthetic ego with a standing car ``gap_m`` ahead on its path."""
    fd = sources.synthetic_file(0)
    scene = sources.scene_of(fd, 0)
    ego, opp = planning.agents(scene, 0.5, 0.5)
    s = ego.s0 + gap_m
    ob = _standing(ego.path.xy(np.array([s]))[0], float(ego.path.heading(np.array([s]))[0]))
    return ego, opp, ob


def test_traffic_makes_driving_into_a_standing_car_unsafe_and_rear_contact_not():
    ego, opp, ob = _blocked(12.0)
    cfg = PlannerConfig()
    g = game_arrays([ego, opp], cfg, [ob])
    assert g.traffic.count[0].sum() > 0  # the ego can reach it
    v = ego.v0
    # at its speed the ego covers ~10 m in two steps; at full braking it stops short
    fast = [traffic_safe(g, 0, t, ego.s0 + v * 0.5 * t, v, 2.0, cfg.dt, cfg.substeps)
            for t in range(cfg.horizon)]
    assert not all(fast)
    assert traffic_safe(g, 0, 0, ego.s0, v, -3.0, cfg.dt, cfg.substeps)
    # the same car just behind the ego, overlapping its rear: not the ego's fault
    s = ego.s0 - 3.0
    behind = _standing(ego.path.xy(np.array([s]))[0], float(ego.path.heading(np.array([s]))[0]))
    g = game_arrays([ego, opp], cfg, [behind])
    assert all(traffic_safe(g, 0, 0, ego.s0, 0.0, a, cfg.dt, cfg.substeps)
               for a in cfg.actions)


def test_culling_changes_no_answer():
    """The arc-length culling against a brute-force check of every obstacle at every
    step (intervals opened to the whole path)."""
    fd, scene = _traffic_scene(10)
    cfg = PlannerConfig()
    ego, opp = planning.agents(scene, 0.5, 0.5)
    obs = planning.traffic_obstacles("log", fd, scene)
    t_root = scene.pair.frame * scene.dt
    g = game_arrays([ego, opp], cfg, obs, t_root)
    v = len(obs)
    brute = g._replace(traffic=g.traffic._replace(
        near=np.broadcast_to(np.arange(v, dtype=np.int32), (2, cfg.horizon, v)).copy(),
        count=np.full((2, cfg.horizon), v, np.int32),
        lo=np.full((2, cfg.horizon, v), -np.inf), hi=np.full((2, cfg.horizon, v), np.inf)))
    rng = np.random.default_rng(0)
    disagree, unsafe = 0, 0
    for _ in range(3000):
        agent, t = int(rng.integers(2)), int(rng.integers(cfg.horizon))
        a = (ego, opp)[agent]
        s = a.s0 + rng.uniform(0, a.vmax * t * cfg.dt + 0.1)
        vel, acc = rng.uniform(0, a.vmax), float(rng.choice(cfg.actions))
        got = traffic_safe(g, agent, t, s, vel, acc, cfg.dt, cfg.substeps)
        want = traffic_safe(brute, agent, t, s, vel, acc, cfg.dt, cfg.substeps)
        disagree += got != want
        unsafe += not want
    assert disagree == 0 and unsafe > 0


def test_a_plan_amid_traffic_never_overlaps_it():
    ego, opp, ob = _blocked(18.0)
    cfg = PlannerConfig()
    free = plan([ego, opp], cfg, "mcts", iterations=5000, seed=0)
    res = plan([ego, opp], cfg, "mcts", iterations=5000, seed=0, obstacles=[ob])
    assert res.traffic == 1 and res.traffic_near == 1 and res.near_ids == (99,)

    def hits(r):
        s, v = ego.s0, ego.v0
        out = 0
        for acc in r.ego_actions:
            for _ in range(cfg.substeps):
                from planner.game.dynamics import advance
                s, v = advance(s, v, acc, cfg.substep_s, ego.vmax)
                x, y = ego.path.xy(np.array([s]))[0]
                h = float(ego.path.heading(np.array([s]))[0])
                out += boxes_overlap((x, y, h, ego.length / 2, ego.width / 2),
                                     (*ob.xy[0], ob.heading[0], ob.length / 2, ob.width / 2))
        return out
    assert hits(free) > 0  # without the check the plan drives into it
    assert res.safe and hits(res) == 0


def test_closed_loop_replays_and_counts_traffic():
    from planner.loop.closed_loop import SimConfig, simulate
    fd, scene = _traffic_scene(10)
    ego, opp = planning.agents(scene, 0.9, 0.2)
    cfg, sim = PlannerConfig(), SimConfig(duration_s=3.0, iterations=1500)
    out = {}
    for kind in ("none", "log"):
        traffic = planning.loop_traffic(kind, fd, scene, sim.duration_s, sim.sim_dt)
        res = simulate(ego, opp, (scene.ego.s_ip, scene.opponent.s_ip), cfg, sim, None, 0,
                       traffic)
        assert len(res.traffic_ids) == traffic.vehicles >= 8
        assert res.traffic_xy.shape == (len(res.t), len(res.traffic_ids), 2)
        assert len(res.traffic_near) == len(res.t) - 1
        out[kind] = res
    assert not any(out["none"].traffic_near) and any(out["log"].traffic_near)
    assert out["log"].traffic_outcome["traffic_collisions_at_fault"] == 0
    # the world is the log: a replayed vehicle is where it was recorded
    k, i = 5, 0
    tr = next(t for t in scene.traffic if t.track_id == out["log"].traffic_ids[i])
    f = scene.pair.frame + k
    if tr.first_frame <= f <= tr.last_frame:
        assert np.allclose(out["log"].traffic_xy[k, i], tr.xy[tr.index(f)])


def test_loop_traffic_rejects_bad_sources():
    from planner.loop.loop_traffic import LoopTraffic
    with pytest.raises(ValueError):
        LoopTraffic("everything")
    with pytest.raises(ValueError):
        LoopTraffic("predicted")  # no view
    with pytest.raises(DataError):
        planning.traffic_obstacles("oracle", None, None)


def test_real_pairs_carry_their_traffic(interaction_root):
    fd = sources.load_file(str(interaction_root), "DR_USA_Roundabout_FT", 3)
    scene = sources.scene_of(fd, 2)
    log = planning.traffic_obstacles("log", fd, scene)
    pred = planning.traffic_obstacles("predicted", fd, scene)
    n_log = len({o.vehicle_id for o in log})
    n_pred = len({o.vehicle_id for o in pred})
    assert n_log >= 3 and 1 <= n_pred <= n_log
    assert all(o.vehicle_id not in (scene.pair.ego_id, scene.pair.opponent_id) for o in log)
    ego, opp = planning.agents(scene, 0.5, 0.5)
    res = plan([ego, opp], PlannerConfig(), "ph-mcts", None, "none", 3000, 0, obstacles=pred,
               t_root=scene.pair.frame * scene.dt)
    assert res.traffic == n_pred
    assert replace(res, tree=None).to_json()["traffic"] == n_pred


def test_traffic_flags_refuse_bad_values(capsys):
    from phmcts.commands.cli import main
    for argv in (["plan", "--traffic", "oracle"], ["bench", "--traffic", "51"],
                 ["simulate", "--synthetic", "--setting", "both-egoistic", "--traffic", "x"]):
        code = main(argv)
        err = capsys.readouterr().err
        assert code == 2 and "Traceback" not in err and err.strip().count("\n") == 0


def test_bench_reports_the_traffic_ratio(capsys):
    import json

    from phmcts.commands.cli import main
    assert main(["bench", "--iterations", "2000", "--repeats", "2", "--traffic", "10",
                 "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["traffic"]["vehicles"] == 10 and doc["traffic"]["ratio"] > 0


def test_the_learned_loop_heuristic_sees_the_replayed_traffic(interaction_root):
    """With traffic, the closed loop's predictor takes the replayed vehicles' recorded
    histories as neighbours (as in training); without, only the other planned car."""
    from phmcts.wiring import adapters
    from planner.loop.sim_record import Recorder
    fd = sources.load_file(str(interaction_root), "DR_USA_Roundabout_FT", 3)
    scene = sources.scene_of(fd, 2)
    rec = Recorder(5)
    st = np.array([[scene.ego.s0, scene.ego.v0], [scene.opponent.s0, scene.opponent.v0]])
    poses = [(*scene.ego.history[-1], float(scene.ego.track.psi[scene.ego.start])),
             (*scene.opponent.history[-1],
              float(scene.opponent.track.psi[scene.opponent.start]))]
    rec.state(0.0, st, poses, [0.5])
    alone = adapters.loop_heuristic("learned", fd, scene).predict(1, rec.rec)
    amid = adapters.loop_heuristic("learned", fd, scene, traffic="log").predict(1, rec.rec)
    assert alone.modes.shape == amid.modes.shape
    assert not np.allclose(alone.modes, amid.modes)  # the neighbours change the prediction
    again = adapters.loop_heuristic("learned", fd, scene, traffic="none").predict(1, rec.rec)
    assert np.allclose(alone.modes, again.modes)
