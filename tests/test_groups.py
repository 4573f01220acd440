"""Games of M agents and the groups of three they are played on (issue 15, items 2-3)."""

import json
from dataclasses import replace

import numpy as np
import pytest

from data.groups import mine_groups
from data.scene import build_scene
from data.synthetic import SyntheticConfig, generate
from phmcts.wiring import group_planning, planning, sources
from phmcts.commands.cli import main
from planner.values.best_response import best_response
from planner.game.config import PlannerConfig
from planner.game.game import game_arrays
from planner.search.extraction import replay
from planner.search.plan import action_indices, plan
from planner.values.group_value import follower_value

FT = "DR_USA_Roundabout_FT"


def _busy_pair():
    gen = generate(np.random.default_rng(0), SyntheticConfig(traffic=10))
    fd = sources.FileData("synthetic", 0, gen.tracks(), gen.road_map)
    pair = next(p for p in sources.mined(fd) if {p.ego_id, p.opponent_id} == {1, 2})
    return fd, build_scene(fd.tracks, pair, fd.road_map)


def test_a_followers_stats_read_the_others_mean_at_three():
    """At M = 3 a mover's ``ego`` statistic is the mean egoism of the two others, from
    the tree's product sums (its standard error from their second moments)."""
    from planner.search.extraction import action_stats, node_after
    from planner.search.search import search
    fd, scene = _busy_pair()
    cfg = PlannerConfig()
    ego, opp = planning.agents(scene, 0.5, 0.5)
    third = replace(opp, s0=max(0.0, opp.s0 - 12.0))
    g = game_arrays([ego, opp, third], cfg)
    tree = search(g, None, cfg, 6000, 2)
    a = tree.arrays
    first = int(np.argmax([a.visits[c] if c >= 0 else -1 for c in a.child[0]]))
    node = node_after(tree, [first])
    st = action_stats(tree, node, cfg.n_actions, 1)
    seen = 0
    for j, c in enumerate(a.child[node]):
        if c < 0 or a.dead[c] or a.visits[c] < 2:
            continue
        n = a.visits[c]
        assert st.opp[j] == pytest.approx(a.eg[c, 1] / n)
        assert st.ego[j] == pytest.approx((a.eg[c, 0] + a.eg[c, 2]) / 2 / n)
        seen += 1
    assert seen >= 2


def test_follower_value_is_the_exact_best_response_for_one_follower():
    fd, scene = _busy_pair()
    cfg = PlannerConfig()
    ego, opp = planning.agents(scene, 0.5, 0.5)
    res = plan([ego, opp], cfg, "mcts", iterations=3000, seed=1)
    idx = action_indices(cfg, res.actions)
    got = follower_value(game_arrays([ego, opp], cfg), cfg, idx)
    want = best_response(game_arrays([ego, opp], cfg), cfg, idx[0])
    assert got.exact and got.converged
    assert got.ego_value == pytest.approx(want.ego_value, abs=1e-9)
    assert got.follower_actions[0] == want.opponent_actions


@pytest.fixture(scope="module")
def ft000(interaction_root):
    return sources.load_file(str(interaction_root), FT, 0)


def test_groups_of_ft_file_000(ft000):
    pairs = sources.mined(ft000)
    groups = mine_groups(pairs, ft000.tracks)
    # 75 crossing or merging pairs (and 35 in shared lanes, no links), no triangle, 14
    # chains within 2 s of which 13 are observed over the window
    assert sum(p.kind in ("cross", "merge") for p in pairs) == 75 and len(pairs) == 110
    assert len(groups) == 13
    assert groups == mine_groups(sources.mined(ft000, sources.ORDER_OPEN_MINING), ft000.tracks)
    assert all(g.shape == "chain" for g in groups)
    for g in groups:
        ids = list(g.agent_ids)
        assert len(set(ids)) == 3 and len(g.links) == 2
        assert set().union(*({a, b} for a, b, _, _ in g.links)) == set(ids)
        for lead, follow, _, _ in g.links:  # the right of way is the layer order
            assert ids.index(lead) < ids.index(follow)
        for t in (ft000.tracks.by_id(i) for i in ids):
            assert t.observed(g.frame - 10, g.frame + 25)


def test_three_agent_plans_on_a_real_group(ft000):
    gs = group_planning.group_scene_of(ft000, 1)
    cfg = PlannerConfig()
    agents = group_planning.group_agents(gs, [0.5] * 3, 3)
    ranges = group_planning.group_ranges("noisy-gt", ft000, gs, agents, cfg,
                                         np.random.default_rng(0))
    assert ranges[0] is None and all(r is not None and r.agent == i
                                     for i, r in enumerate(ranges) if i)
    g = game_arrays(agents, cfg)
    for method in ("ph-mcts", "mcts", "ibr"):
        res = plan(agents, cfg, method, ranges, "noisy-gt", 4000, 0)
        assert len(res.actions) == 3 and all(len(a) == cfg.horizon for a in res.actions)
        assert res.safe
        safe, states, _ = replay(g, cfg, action_indices(cfg, res.actions))
        assert safe and states.shape == (cfg.horizon + 1, 3, 2)
        assert res.max_depth <= 3 * cfg.horizon
    val = follower_value(g, cfg, action_indices(cfg, res.actions))
    assert not val.exact and len(val.follower_actions) == 2


def _run(argv, capsys):
    code = main(argv)
    out = capsys.readouterr()
    return code, out.out, out.err


def test_group_cli(interaction_root, capsys, tmp_path):
    root = ["--data-root", str(interaction_root), "--scenario", FT, "--file", "0"]
    code, out, _ = _run(["scenes", "--data-root", str(interaction_root), "--scenario", FT,
                         "--files", "0", "--agents", "3", "--json"], capsys)
    doc = json.loads(out)
    assert code == 0 and doc["scenario"] == FT and len(doc["groups"]) == 13
    assert set(doc["groups"][0]) >= {"file", "agent_ids", "frame"}
    png = tmp_path / "g.png"
    code, out, _ = _run(["plan", *root, "--agents", "3", "--group", "2", "--method", "mcts",
                         "--iterations", "2000", "--traffic", "log", "--json", "--plot",
                         str(png)], capsys)
    doc = json.loads(out)
    assert code == 0 and png.stat().st_size > 10_000
    assert doc["agents"] == doc_groups_ids(interaction_root, 2)
    assert len(doc["actions"]) == 3 and doc["max_depth"] >= 1 and doc["visits_by_layer"]
    assert doc["traffic"] >= 1
    for bad in (["--agents", "3", "--group", "99"], ["--agents", "1", "--group", "0"],
                ["--agents", "3", "--group", "0", "--method", "ibr-converged"]):
        code, _, err = _run(["plan", *root, *bad], capsys)
        assert code == 2 and "Traceback" not in err and err.count("\n") == 1
    code, _, err = _run(["plan", "--agents", "3"], capsys)  # the synthetic scene: a pair
    assert code == 2


def doc_groups_ids(root, i):
    fd = sources.load_file(str(root), FT, 0)
    return list(group_planning.groups_of(fd)[i].agent_ids)


def test_group_closed_loop_infers_each_opponent(ft000):
    from planner.loop.closed_loop import SimConfig
    from planner.loop.group_loop import simulate_group
    from planner.loop.skeleton import LoopHeuristic
    gs = group_planning.group_scene_of(ft000, 1)
    agents = group_planning.group_agents(gs, [0.9, 0.2, 0.2], 3)
    traffic = planning.loop_traffic("log", ft000, gs, 1.0, 0.1)
    res = simulate_group(agents, [a.s_ip for a in gs.agents], PlannerConfig(),
                         SimConfig(duration_s=1.0, iterations=1500),
                         LoopHeuristic("noisy-gt"), 0, traffic)
    assert res.xy.shape == (len(res.t), 3, 2) and res.estimates.shape == (len(res.t), 2)
    assert len(res.t) == 11 and not res.collision
    # the estimates move off the prior once observations arrive (window 1)
    assert np.any(np.abs(res.estimates[-1] - 0.5) > 1e-6)
    assert res.traffic_outcome["traffic_collisions_at_fault"] == 0


def test_group_simulate_cli(interaction_root, capsys):
    root = ["--data-root", str(interaction_root), "--scenario", FT, "--file", "0"]
    code, out, _ = _run(["simulate", *root, "--agents", "3", "--group", "1", "--setting",
                         "both-egoistic", "--heuristic", "noisy-gt", "--duration", "0.5",
                         "--iterations", "1000", "--traffic", "none", "--json"], capsys)
    doc = json.loads(out)
    assert code == 0 and len(doc["agents"]) == 3 and doc["gammas"] == [1.0, 0.8, 0.8]
    assert set(doc["final_estimates"]) == {str(i) for i in doc["agents"][1:]}
    assert {"traffic", "traffic_collisions", "collision", "order"} <= set(doc)
    code, _, err = _run(["simulate", *root, "--agents", "2", "--group", "1", "--setting",
                         "both-egoistic"], capsys)
    assert code == 2 and err.count("\n") == 1


def test_groups_experiment_quick(busy_dataset, tmp_path, capsys):
    out = tmp_path / "g"
    code = main(["experiment", "groups", "--data-root", str(busy_dataset), "--scenario",
                 "SYN_Roundabout", "--split", "all", "--quick", "--traffic", "log",
                 "--methods", "ph-mcts/noisy-gt,mcts", "--out", str(out)])
    assert code == 0
    doc = json.loads((out / "results.json").read_text())
    s = doc["summary"]
    assert doc["settings"]["traffic"] == "log" and len(doc["records"]) == 3 * 2 * 2
    assert set(s["cells"]) == {"ph-mcts/noisy-gt@2", "ph-mcts/noisy-gt@3", "mcts@2", "mcts@3"}
    for c in s["cells"].values():
        assert c["runs"] == 3 and 0 < c["depth_share"]["mean"] <= 1
    rec = doc["records"][0]
    assert rec["layers"] == rec["agents"] * 5 and rec["value_exact"] == (rec["agents"] == 2)
    report = (out / "report.md").read_text()
    assert "Paired" in report and (out / "depth.png").stat().st_size > 5000
    m3 = s["cells"]["mcts@3"]["depth"]["mean"]
    assert f"{m3:.2f}" in report
    code = main(["experiment", "groups", "--data-root", str(busy_dataset), "--scenario",
                 "SYN_Roundabout", "--agents", "4", "--out", str(tmp_path / "bad")])
    assert code == 2
