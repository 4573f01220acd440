"""Hand-checkable planner tests: dynamics, collision, a tiny game with a known optimum,
tree invariants, determinism, sub-step collisions, no safe plan, IBR, ranges."""

import itertools

import numpy as np
import pytest

from data.prediction import Prediction
from data.refpath import ReferencePath
from planner.game.config import PlannerConfig
from planner.game.dynamics import advance
from planner.game.game import Agent, game_arrays
from planner.game.ranges import ranges_from_prediction
from planner.search.plan import plan
from planner.search.tree import UNSAFE
from planner.search.extraction import replay
from planner.game.safety import boxes_overlap, step_clear
from planner.search.search import search


def _line(start, direction, length=200.0):
    d = np.asarray(direction, float) / np.linalg.norm(direction)
    return ReferencePath(np.asarray(start, float) + np.outer(np.linspace(0, length, 401), d))


def _crossing(v_e=8.0, v_o=8.0, s_e=20.0, s_o=22.0, gamma=(0.5, 0.5), vmax=12.0):
    """Ego eastward and opponent northward, crossing at the origin 40 m along each."""
    ego = Agent(_line((-40, 0), (1, 0)), s_e, v_e, 4.6, 1.8, gamma[0], vmax)
    opp = Agent(_line((0, -40), (0, 1)), s_o, v_o, 4.6, 1.8, gamma[1], vmax)
    return ego, opp


def test_advance_is_exact_at_the_speed_bounds():
    assert advance(0.0, 2.0, -3.0, 1.0, 10.0) == pytest.approx((2.0 / 3.0, 0.0))
    assert advance(0.0, 10.0, 2.0, 1.0, 11.0) == pytest.approx((10.75, 11.0))
    assert advance(5.0, 4.0, 1.0, 0.5, 11.0) == pytest.approx((7.125, 4.5))


def test_boxes_overlap():
    box = (0.0, 0.0, 0.0, 2.3, 0.9)
    assert boxes_overlap(box, (4.0, 0.0, 0.0, 2.3, 0.9))      # nose to tail, 0.6 m
    assert not boxes_overlap(box, (4.8, 0.0, 0.0, 2.3, 0.9))
    assert not boxes_overlap(box, (0.0, 1.9, 0.0, 2.3, 0.9))  # side by side
    # Rotated: a box across the other's nose.
    assert boxes_overlap(box, (3.0, 0.0, np.pi / 2, 2.3, 0.9))
    assert not boxes_overlap(box, (3.3, 0.0, np.pi / 2, 2.3, 0.9))


def test_a_crossing_between_steps_is_caught_only_by_substeps():
    # Both 5 m before the crossing at 20 m/s: they meet at t = 0.25 s, apart at 0 and 0.5 s.
    ego = Agent(_line((-40, 0), (1, 0)), 35.0, 20.0, 4.6, 1.8, 0.5, 25.0)
    opp = Agent(_line((0, -40), (0, 1)), 35.0, 20.0, 4.6, 1.8, 0.5, 25.0)
    coarse = PlannerConfig(substep_s=0.5, collision_margin_m=0.0)
    fine = PlannerConfig(collision_margin_m=0.0)
    for cfg, expect in ((coarse, True), (fine, False)):
        g = game_arrays([ego, opp], cfg)
        assert _step_safe(g, cfg, 35.0, 20.0, 0.0, 35.0, 20.0, 0.0) is expect
    g = game_arrays([ego, opp], fine)
    keep = np.full(5, fine.actions.index(0.0))
    assert not replay(g, fine, [keep, keep])[0]


def _step_safe(g, cfg, se, ve, ae, so, vo, ao):
    """One joint step of a pair safe: each agent's check once both have chosen."""
    s, v, a = np.array([se, so]), np.array([ve, vo]), np.array([ae, ao], float)
    s1 = np.array([advance(s[i], v[i], a[i], cfg.dt, g.vmax[i])[0] for i in range(2)])
    return all(step_clear(g, 0, k, (s, v, a, s1), cfg.dt, cfg.substeps) for k in range(2))


def _backward_induction(ego, opp, cfg):
    """Subgame-perfect values of the alternating tree by brute force."""
    g = game_arrays([ego, opp], cfg)
    n, a = cfg.horizon, cfg.n_actions

    def leaf(seq_e, seq_o):
        safe, _, (re, ro) = replay(g, cfg, [seq_e, seq_o])
        return (re, ro) if safe else (0.0, 0.0)

    def value(seq_e, seq_o):
        t = len(seq_o)
        if t == n:
            return leaf(seq_e, seq_o), (seq_e, seq_o)
        who = 0 if len(seq_e) == t else 1
        best = None
        for j in range(a):
            v, s = value(seq_e + [j], seq_o) if who == 0 else value(seq_e, seq_o + [j])
            if best is None or v[who] > best[0][who] + 1e-12:
                best = (v, s)
        return best

    return value([], [])


def test_tiny_game_reaches_the_known_optimum():
    cfg = PlannerConfig(actions=(-3.0, 0.0, 2.0), horizon=2, c=0.5, min_visit_share=0.2)
    ego, opp = _crossing(v_e=9.0, v_o=9.0, s_e=28.0, s_o=30.0, gamma=(1.0, 1.0))
    (ve, vo), (se, so) = _backward_induction(ego, opp, cfg)
    res = plan([ego, opp], cfg, "mcts", iterations=20000, seed=3)
    assert res.safe
    assert res.ego_reward == pytest.approx(ve, abs=1e-9)
    assert res.opponent_reward == pytest.approx(vo, abs=1e-9)


def _tree(ranges=None, seed=0, iterations=5000):
    cfg = PlannerConfig()
    ego, opp = _crossing()
    g = game_arrays([ego, opp], cfg)
    return cfg, g, search(g, ranges, cfg, iterations, seed)


def test_tree_invariants():
    cfg = PlannerConfig()
    ego, opp = _crossing()
    traj = opp.path.xy(opp.s0 + opp.v0 * 0.1 * np.arange(1, 31))
    pred = Prediction.from_ground_truth(traj, 0.1, 0, 1, np.random.default_rng(0))
    for ranges in (None, ranges_from_prediction(pred, opp, cfg)):
        _, _, t = _tree(ranges)
        a, n = t.arrays, t.nodes
        assert a.visits[0] == t.iterations == 5000
        for i in range(n):
            kids = a.child[i][a.child[i] >= 0]
            assert a.visits[i] == a.visits[kids].sum() + a.own[i]
            assert np.all(a.child[i] >= UNSAFE)
        v = a.visits[:n]
        q = t.q(slice(0, n))
        mean = q / v[:, None]
        assert np.all((mean >= 0) & (mean <= 1 + 1e-12))
        # the searched reward (w_conf <= 1) of the agent whose action led to a node is
        # at most its reward there
        mover = (a.depth[1:n] - 1) % 2
        assert np.all(a.qs[1:n] <= q[np.arange(1, n), mover] + 1e-9)
        assert np.all((a.wconf[:n] >= 0) & (a.wconf[:n] <= 1 + 1e-9))
        # the squares' sums bound the sums (Cauchy-Schwarz) and egoism lies in [0, 1]
        assert np.all(a.eg[:n] ** 2 <= a.eg2[:n, :2] * v[:, None] + 1e-9)
        assert np.all((a.eg[:n] >= 0) & (a.eg[:n] <= v[:, None] + 1e-9))
        parents = a.parent[1:n]
        assert np.all(a.depth[1:n] == a.depth[parents] + 1)


def test_uct_reads_from_its_table_what_it_would_compute():
    """The table holds UCT's terms exactly, and selection with it picks what selection
    without it (every term computed in line, past the table's rows) picks, at every
    node of a tree whose root holds more visits than the table has rows."""
    import math

    from planner.search.mcts import select_child
    from planner.search.tree import UCT_ROWS, uct_table
    tab = uct_table()
    for n in (1, 2, 3, 7, 1000, UCT_ROWS - 1):
        assert tab[n, 0] == math.sqrt(2.0 * math.log(n))
        assert (tab[n, 1], tab[n, 2]) == (1.0 / n, math.sqrt(1.0 / n))
    cfg, _, t = _tree(iterations=UCT_ROWS + 5000)
    a = t.arrays
    assert a.visits[0] > UCT_ROWS
    in_line = np.zeros((1, 3))  # no rows: every term computed
    for node in range(0, t.nodes, 97):
        assert select_child(a, node, cfg.c, tab) == select_child(a, node, cfg.c, in_line)


def test_same_seed_same_result_and_seeds_matter():
    _, _, t1 = _tree(seed=4)
    _, _, t2 = _tree(seed=4)
    _, _, t3 = _tree(seed=5)
    for k in ("visits", "eg", "child", "state"):
        np.testing.assert_array_equal(getattr(t1.arrays, k), getattr(t2.arrays, k))
    assert not np.array_equal(t1.arrays.visits, t3.arrays.visits)
    r1 = plan(_crossing(), PlannerConfig(), "ibr", iterations=3000, seed=2)
    r2 = plan(_crossing(), PlannerConfig(), "ibr", iterations=3000, seed=2)
    assert r1.to_json() | {"wall_time_s": 0} == r2.to_json() | {"wall_time_s": 0}


def test_no_safe_plan_brakes_and_flags():
    ego, opp = _crossing(s_e=40.0, s_o=40.0)  # overlapping at the crossing already
    res = plan([ego, opp], PlannerConfig(), "ph-mcts", iterations=2000, seed=0)
    assert not res.safe
    assert res.ego_actions == (-3.0,) * 5 and res.opponent_actions == (-3.0,) * 5


def test_full_plan_even_when_the_tree_is_shallow():
    res = plan(_crossing(), PlannerConfig(), "mcts", iterations=50, seed=0)
    assert len(res.ego_actions) == 5 and len(res.opponent_actions) == 5
    assert res.max_depth < 10 and res.safe


def test_wall_time_budget_is_anytime():
    res = plan(_crossing(), PlannerConfig(), "ph-mcts", iterations=None, seed=0,
               time_budget_s=0.05)
    assert res.iterations > 1000 and len(res.ego_actions) == 5


def test_ibr_spends_at_most_the_budget():
    res = plan(_crossing(), PlannerConfig(), "ibr", iterations=6000, seed=1)
    assert 0 < res.iterations <= 6000 and res.method == "ibr"


def test_ibr_converged_stops_at_a_fixed_point_of_the_best_responses():
    """Run to convergence, the last round's best responses (same seeds every round)
    reproduce the returned sequences; the capped variant stays within its budget."""
    from planner.search.plan import IBR_MAX_ROUNDS, _others_fixed
    from planner.search.search import search
    from planner.search.extraction import extract
    cfg = PlannerConfig()
    ego, opp = _crossing()
    res = plan([ego, opp], cfg, "ibr-converged", iterations=3000, seed=3)
    assert res.method == "ibr-converged" and 1 <= res.rounds <= IBR_MAX_ROUNDS
    assert res.iterations == 2 * 3000 * res.rounds  # the whole budget per search
    if res.converged:
        acts = np.asarray(cfg.actions)
        e = np.searchsorted(acts, res.ego_actions)
        o = np.searchsorted(acts, res.opponent_actions)
        g = game_arrays([ego, opp], cfg)
        e2 = extract(search(g, None, cfg, 3000, 3000, allowed=_others_fixed(
            cfg, np.stack([e, o]), 0)), cfg)[0][0]
        o2 = extract(search(g, None, cfg, 3000, 3001, allowed=_others_fixed(
            cfg, np.stack([e, o]), 1)), cfg)[0][1]
        np.testing.assert_array_equal(e2, e)
        np.testing.assert_array_equal(o2, o)
    capped = plan([ego, opp], cfg, "ibr", iterations=3000, seed=3)
    assert capped.iterations <= 3000 and capped.converged in (True, False)


def test_sv_ranges_of_a_constant_speed_prediction():
    cfg = PlannerConfig()
    _, opp = _crossing()
    traj = opp.path.xy(opp.s0 + 8.0 * 0.1 * np.arange(1, 31))
    pred = Prediction(np.repeat(traj[None], 2, 0), np.array([0.5, 0.5]),
                      np.broadcast_to(np.eye(2) * 0.16, (2, 30, 2, 2)).copy(), 0.1, 0, 1)
    r = ranges_from_prediction(pred, opp, cfg)
    np.testing.assert_allclose(r.mean[0, :, 0], opp.s0 + 4.0 * np.arange(1, 6), atol=1e-6)
    np.testing.assert_allclose(r.mean[0, :, 1], 8.0, atol=1e-6)
    xy = ranges_from_prediction(pred, opp, PlannerConfig(range_space="xy"))
    np.testing.assert_allclose(xy.mean[1], traj[4:25:5])


def test_sv_range_speed_is_the_end_of_step_speed():
    """Under constant acceleration the range centre is the speed at the step's end (what
    a tree node holds), not the step's average speed half a step earlier."""
    cfg = PlannerConfig()
    _, opp = _crossing()
    t = 0.1 * np.arange(1, 31)
    for a in (-1.5, 1.0):
        traj = opp.path.xy(opp.s0 + opp.v0 * t + 0.5 * a * t ** 2)
        pred = Prediction(traj[None], np.ones(1), np.broadcast_to(
            np.eye(2) * 0.16, (1, 30, 2, 2)).copy(), 0.1, 0, 1)
        r = ranges_from_prediction(pred, opp, cfg)
        grid = cfg.dt * np.arange(1, 6)
        np.testing.assert_allclose(r.mean[0, :, 1], opp.v0 + a * grid, atol=1e-6)
        np.testing.assert_allclose(r.mean[0, :, 0],
                                   opp.s0 + opp.v0 * grid + 0.5 * a * grid ** 2, atol=1e-6)


def _opponent_layer_share(tree):
    """Share of the first opponent layer's visits that its most visited node holds."""
    a = tree.arrays
    kids = a.child[0][a.child[0] >= 0]
    first = kids[np.argmax(a.visits[kids])]
    grand = a.child[first][a.child[first] >= 0]
    return a.visits[grand].max() / a.visits[grand].sum()


def test_heuristic_concentrates_opponent_layers():
    """With the opponent's true behaviour as the heuristic, the first opponent layer
    concentrates its visits (paper Table II)."""
    cfg = PlannerConfig()
    ego, opp = _crossing(s_o=10.0)
    traj = opp.path.xy(opp.s0 + 8.0 * 0.1 * np.arange(1, 31))
    pred = Prediction.from_ground_truth(traj, 0.1, 0, 1, np.random.default_rng(0))
    ranges = ranges_from_prediction(pred, opp, cfg)
    g = game_arrays([ego, opp], cfg)
    guided = search(g, ranges, cfg, 20000, 0)
    plain = search(g, None, cfg, 20000, 0)
    assert _opponent_layer_share(guided) > _opponent_layer_share(plain) + 0.1


def test_sequence_numbers_decode_to_every_sequence_once():
    """The best response and the interaction gain enumerate a^N sequence numbers: each
    must decode to a distinct sequence, digit t the action of step t."""
    from planner.values.best_response import decode
    for a, n in ((3, 4), (6, 2)):
        seq = np.zeros(n, np.int64)
        seen = []
        for code in range(a ** n):
            decode(code, a, seq)
            seen.append(tuple(int(x) for x in seq))
        assert sorted(seen) == sorted(itertools.product(range(a), repeat=n))
        decode(a + 2, a, seq)  # 1 * a + 2: step 0 takes action 2, step 1 action 1
        assert list(seq[:2]) == [2, 1]


def _reference_step_safe(g, cfg, se, ve, ae, so, vo, ao):
    """Every sub-step's box test written out, with no pruning."""
    from planner.game.dynamics import pose
    if advance(se, ve, ae, cfg.dt, g.vmax[0])[0] > g.length[0]:
        return False
    if advance(so, vo, ao, cfg.dt, g.vmax[1])[0] > g.length[1]:
        return False
    for k in range(cfg.substeps + 1):
        tau = cfg.dt * k / cfg.substeps
        pe = pose(g.path[0], g.ds[0], advance(se, ve, ae, tau, g.vmax[0])[0])
        po = pose(g.path[1], g.ds[1], advance(so, vo, ao, tau, g.vmax[1])[0])
        if boxes_overlap((*pe, g.hl[0], g.hw[0]), (*po, g.hl[1], g.hw[1])):
            return False
    return True


@pytest.mark.parametrize("scene", ["crossing", "synthetic merge"])
def test_pruned_collision_checks_equal_the_substep_tests(scene):
    """The clearance, reach and early-exit shortcuts never change an answer."""
    cfg = PlannerConfig()
    if scene == "crossing":
        ego, opp = _crossing(s_e=30.0, s_o=30.0)
    else:
        from data.scene import build_scene
        from phmcts.wiring import planning, sources
        fd = sources.synthetic_file(0, contested=True)
        sc = build_scene(fd.tracks, sources.mined(fd)[0], fd.road_map)
        ego, opp = planning.agents(sc, 0.5, 0.5)
    g = game_arrays([ego, opp], cfg)
    rng = np.random.default_rng(0)
    reach = cfg.horizon * cfg.dt * np.array([ego.vmax, opp.vmax])
    unsafe = 0
    for _ in range(3000):
        se, so = ego.s0 + rng.uniform(0, reach[0]), opp.s0 + rng.uniform(0, reach[1])
        ve, vo = rng.uniform(0, ego.vmax), rng.uniform(0, opp.vmax)
        ae, ao = rng.choice(cfg.actions, 2)
        want = _reference_step_safe(g, cfg, se, ve, ae, so, vo, ao)
        assert _step_safe(g, cfg, se, ve, ae, so, vo, ao) == want
        unsafe += not want
    assert 30 < unsafe < 2970  # both answers were exercised


def test_clearance_is_a_lower_bound():
    from planner.game.dynamics import pose
    cfg = PlannerConfig()
    ego, opp = _crossing(s_e=25.0, s_o=28.0)
    g = game_arrays([ego, opp], cfg)
    s_o = np.linspace(opp.s0, opp.s0 + cfg.horizon * cfg.dt * opp.vmax, 2000)
    pts_o = np.array([pose(g.path[1], g.ds[1], s)[:2] for s in s_o])
    clear_e = g.clear[0, 1]
    finite = np.flatnonzero(np.isfinite(clear_e))
    assert len(finite) > 50
    for i in finite:
        d = np.hypot(*(pts_o - g.path[0, :2, i]).T).min()
        assert clear_e[i] <= d + 1e-9
    assert np.nanmax(np.where(np.isfinite(clear_e), clear_e, np.nan)) > 5.0


def test_action_stats_read_the_tree():
    from planner.search.extraction import action_stats
    cfg, g, t = _tree(iterations=6000)
    a = t.arrays
    node = int(a.child[0][a.child[0] >= 0][0])
    st = action_stats(t, node, cfg.n_actions)
    kids = a.child[node]
    ok = kids >= 0
    np.testing.assert_array_equal(st.visits[ok], a.visits[kids[ok]])
    r, noise = st.values(g.gamma[1])  # the tree's own gamma: its opponent mean reward
    np.testing.assert_allclose(r[ok], t.q(kids[ok])[:, 1] / a.visits[kids[ok]])
    assert np.all(noise[ok] > 0) and np.all(np.isnan(r[~ok]))
    first = a.first[kids[ok], 2]
    assert np.all((first > 0) & (first < a.visits[kids[ok]]))  # both halves saw them
    assert a.first[0, 2] == 3000  # the root's first half: half the iterations


def test_the_search_generator():
    from planner.search.rng import new_state, uniform
    s1, s2 = new_state(5), new_state(5)
    x = np.array([uniform(s1) for _ in range(20000)])
    assert np.array_equal(x[:10], [uniform(s2) for _ in range(10)])
    assert 0 <= x.min() and x.max() < 1 and abs(x.mean() - 0.5) < 0.01
    assert abs(np.corrcoef(x[:-1], x[1:])[0, 1]) < 0.03


def test_best_response_is_exhaustive():
    import itertools

    from planner.values.best_response import best_response, stackelberg_value
    cfg = PlannerConfig()
    for gammas, ego_idx in (((1.0, 0.8), [5, 5, 4, 4, 3]), ((0.2, 0.9), [0, 1, 2, 3, 3])):
        g = game_arrays(_crossing(gamma=gammas), cfg)
        br = best_response(g, cfg, ego_idx)
        top_o, top_e = -1.0, -1.0
        for seq in itertools.product(range(cfg.n_actions), repeat=cfg.horizon):
            safe, _, (re, ro) = replay(g, cfg, [ego_idx, seq])
            re, ro = (re, ro) if safe else (0.0, 0.0)
            if ro > top_o or (ro == top_o and re > top_e):  # ties: the leader's favour
                top_o, top_e = ro, re
        assert br.opponent_value == pytest.approx(top_o, abs=1e-12)
        assert br.ego_value == pytest.approx(top_e, abs=1e-12)
        answer = [cfg.actions.index(a) for a in br.opponent_actions]
        safe, _, (re, _) = replay(g, cfg, [ego_idx, answer])
        assert (re if safe else 0.0) == pytest.approx(br.ego_value)
    with pytest.raises(ValueError):
        best_response(g, cfg, [0, 1, 2])
    with pytest.raises(ValueError):
        stackelberg_value(*_crossing(), cfg, [0.5] * cfg.horizon)


def test_interaction_gain_by_brute_force():
    import itertools

    from planner.game.coupling import coupling
    cfg = PlannerConfig(actions=(-3.0, 0.0, 2.0), horizon=3)
    for s_o, coupled in ((27.0, True), (0.0, False)):  # both near the crossing; or not
        g = game_arrays(_crossing(s_e=26.0, s_o=s_o, gamma=(1.0, 1.0)), cfg)
        seqs = list(itertools.product(range(3), repeat=3))
        joint, solo_e, solo_o = -1.0, -1.0, -1.0
        for se in seqs:
            for so in seqs:
                safe, _, (fe, fo) = replay(g, cfg, [se, so])  # gammas 1: R is own egoism
                solo_e, solo_o = max(solo_e, fe), max(solo_o, fo)
                if safe:
                    joint = max(joint, fe + fo)
        c = coupling(g, cfg)
        assert c.solo_ego == pytest.approx(solo_e) and c.solo_opponent == pytest.approx(solo_o)
        assert c.joint == pytest.approx(joint)
        assert (c.interaction_gain > 1e-9) == coupled
        assert c.interaction_gain == pytest.approx(solo_e + solo_o - joint, abs=1e-12)
    g = game_arrays(_crossing(s_e=28.0, s_o=29.0), cfg)  # too close to stop: no safe plan
    assert coupling(g, cfg).interaction_gain is None


def test_the_planner_runs_without_torch():
    """planner/ never needs torch: plan a scene and run a short closed loop in a process
    where importing torch fails."""
    import subprocess
    import sys
    from pathlib import Path
    code = (
        "import sys\n"
        "class Block:\n"
        "    def find_spec(self, name, path=None, target=None):\n"
        "        if name.split('.')[0] in ('torch', 'gymnasium', 'pettingzoo'):\n"
        "            raise ImportError(name + ' is blocked in this test')\n"
        "sys.meta_path.insert(0, Block())\n"
        "from tests.test_planner import _crossing\n"
        "from planner.game.config import PlannerConfig\n"
        "from planner.search.plan import plan\n"
        "from planner.loop.closed_loop import LoopHeuristic, SimConfig, simulate\n"
        "ego, opp = _crossing()\n"
        "r = plan([ego, opp], PlannerConfig(), 'mcts', iterations=500, seed=0)\n"
        "s = simulate(ego, opp, (40.0, 40.0), PlannerConfig(), SimConfig(duration_s=0.3,"
        " iterations=300), LoopHeuristic('none'), 0)\n"
        "assert 'torch' not in sys.modules and 'gymnasium' not in sys.modules\n"
        "print('ok', r.safe, len(s.t))\n")
    root = Path(__file__).resolve().parents[1]
    out = subprocess.run([sys.executable, "-c", code], cwd=root, capture_output=True,
                         text=True, env={"PYTHONPATH": str(root), "PATH": "/usr/bin:/bin"})
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.startswith("ok")


def test_range_centres_match_the_recorded_first_action(interaction_root):
    """Noise-free recorded futures of the first 16 mined FT validation pairs: the level of
    acceleration that the (s, v) range centre of step 1 implies equals the one of the
    recorded speed at 0.5 s far more often with the end-of-step speed than with the
    step-average speed (measured: 13 and 5 of 16)."""
    from phmcts.wiring import planning
    from phmcts.wiring.pairs import scene_for, select_pairs
    cfg = PlannerConfig()
    acts = np.asarray(cfg.actions)
    hits = {"end": 0, "average": 0}
    for p in select_pairs(str(interaction_root), "DR_USA_Roundabout_FT", "val", 16):
        _, scene = scene_for({"pair": p, "data_root": str(interaction_root)})
        _, opp = planning.agents(scene, 0.5, 0.5)
        pred = Prediction(scene.opponent.future[:30][None], np.ones(1), np.broadcast_to(
            np.eye(2) * 1e-4, (1, 30, 2, 2)).copy(), 0.1, 0, 1)
        r = ranges_from_prediction(pred, opp, cfg)
        a = scene.opponent

        def level(v):
            return acts[np.argmin(np.abs(acts - (v - opp.v0) / cfg.dt))]

        truth = level(a.v[a.start + 5])
        hits["end"] += level(r.mean[0, 0, 1]) == truth
        hits["average"] += level((r.mean[0, 0, 0] - opp.s0) / cfg.dt) == truth
    assert hits["end"] >= 12 and hits["average"] <= 8, hits
