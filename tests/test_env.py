"""The Gymnasium environment (issue 46): Gymnasium's own checker on the synthetic
roundabout, a real scene and a synthetic junction with every driver, the episode as
``simulate``'s loop step for step, the reward as the loop's realised reward, the vector
env, and one clear error for each bad input."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium")  # (in the test extra: CI always has it)
from gymnasium.utils.env_checker import check_env  # noqa: E402

from data.errors import DataError  # noqa: E402
from phmcts.env import ENV_ID, FlattenObservation, InteractionEnv  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
# the one warning the checker gives, explained in docs/env.md (the action is in m/s^2, the
# game's bounds; RescaleAction maps it to [-1, 1] for a learner that wants that)
pytestmark = pytest.mark.filterwarnings("ignore:.*symmetric and normalized space")
FAST = dict(iterations=400, duration_s=1.0)


def _run(env, action=1.0, seed=0, options=None):
    obs, info = env.reset(seed=seed, options=options)
    total, steps = 0.0, 0
    while True:
        obs, r, term, trunc, info = env.step(np.array([action], dtype=np.float32))
        total, steps = total + r, steps + 1
        assert env.observation_space.contains(obs)
        if term or trunc:
            return total, steps, term, trunc, info


@pytest.mark.parametrize("kw", [dict(opponent="idm"), dict(opponent="log", heuristic="none"),
                                dict(opponent="ph-mcts", heuristic="none", **FAST),
                                dict(opponent="idm", action_type="discrete")])
def test_gymnasiums_checker_passes_on_the_synthetic_roundabout(kw):
    env = InteractionEnv(**kw)
    check_env(env, skip_render_check=True)
    env.close()


@pytest.mark.real
@pytest.mark.parametrize("opponent", ["idm", "log", "ph-mcts"])
def test_gymnasiums_checker_passes_on_a_real_scene(interaction_root, opponent):
    env = InteractionEnv(data_root=str(interaction_root), scenario="DR_USA_Roundabout_FT",
                         opponent=opponent, pairs=2, traffic_view="log", **FAST)
    check_env(env, skip_render_check=True)
    total, steps, term, trunc, info = _run(env)
    assert steps == 10 and trunc and not term  # 1 s of 0.1 s steps
    assert total == pytest.approx(info["outcome"]["ego_realised_reward"], abs=1e-3)
    env.close()


def test_a_junction_the_project_does_not_have():
    env = InteractionEnv(scenario="SYN_Junction_X120", opponent="idm", pairs=3,
                         prediction=False)
    check_env(env, skip_render_check=True)
    _, _, _, _, info = _run(env, action=2.0)
    assert info["outcome"]["collisions"] in (0, 1)  # (reported, whatever the policy)
    env.close()


def test_registered_under_its_id_and_importable_by_entry_point():
    env = gym.make(ENV_ID, opponent="idm")
    obs, _ = env.reset(seed=3)
    flat = FlattenObservation(env)
    assert flat.observation_space.shape == (8 + 8 + 48,)
    env.close()
    code = ("import gymnasium as gym, sys\n"
            "env = gym.make('phmcts.env:phmcts/Interaction-v0', opponent='idm')\n"
            "env.reset(seed=0); print('ok')\n"
            "import phmcts.commands.cli\n")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                         text=True)
    assert out.returncode == 0 and out.stdout.startswith("ok"), out.stderr[-1500:]
    cli = subprocess.run([sys.executable, "-c", "import sys, phmcts.commands.cli; "
                          "print('gymnasium' in sys.modules)"], cwd=ROOT,
                         capture_output=True, text=True)
    assert cli.stdout.strip() == "False"  # the command line does not import gymnasium


def test_the_episode_is_simulates_loop_step_for_step():
    """The ego's actions of `simulate`'s loop fed to the environment as its policy give
    the same loop: both cars' states at every step, the opponent planning as it did."""
    from phmcts.wiring import planning
    from planner.loop.closed_loop import LoopHeuristic, SimConfig, simulate
    env = InteractionEnv(opponent="ph-mcts", heuristic="none", iterations=600,
                         duration_s=1.5, gamma_ego=1.0, gamma_opponent=0.8, traffic="none")
    _, info = env.reset(seed=0, options={"episode": 0, "loop_seed": 4})
    scene = env._ep.setup.scene
    assert (scene.pair.file, scene.pair.ego_id) == (0, 1)
    ego, opp = planning.agents(scene, 1.0, 0.8)
    res = simulate(ego, opp, (scene.ego.s_ip, scene.opponent.s_ip), env._ep.setup.cfg,
                   SimConfig(duration_s=1.5, iterations=600, belief="fixed"),
                   LoopHeuristic("none"), 4)
    for k in range(len(res.t) - 1):
        np.testing.assert_allclose(env._ep.stepper.st, np.stack([res.s[k], res.v[k]], 1),
                                   atol=1e-12)
        obs, r, term, trunc, info = env.step(np.array([res.a[k][0]], dtype=np.float32))
        if term or trunc:
            break
    np.testing.assert_allclose(env._ep.stepper.st[:, 0], res.s[k + 1], atol=1e-12)
    env.close()


def test_the_rewards_add_up_to_the_loops_realised_reward():
    env = InteractionEnv(opponent="idm", gamma_ego=0.3)
    total, steps, term, trunc, info = _run(env, action=0.0)
    out = info["outcome"]
    assert total == pytest.approx(out["ego_realised_reward"], abs=1e-4)  # (rounded to 4)
    assert out["opponent_realised_reward"] is None  # IDM has no gamma
    assert steps == 80 or term
    env.close()


def test_the_vector_env_runs_two_workers():
    from gymnasium.vector import AsyncVectorEnv
    envs = AsyncVectorEnv([lambda: InteractionEnv(opponent="idm") for _ in range(2)])
    obs, _ = envs.reset(seed=[0, 1])
    assert obs["self"].shape == (2, 8)
    obs, r, term, trunc, _ = envs.step(np.ones((2, 1), dtype=np.float32))
    assert r.shape == (2,) and np.all(np.isfinite(r))
    envs.close()


def test_bad_input_is_one_clear_error(tmp_path):
    env = InteractionEnv(opponent="idm")
    with pytest.raises(DataError, match="before reset"):
        env.step(np.array([0.0], dtype=np.float32))
    env.reset(seed=0)
    for bad in (np.array([np.nan]), np.array([5.0]), np.array([0.0, 1.0]), "fast"):
        with pytest.raises((DataError, ValueError), match="action"):
            env.step(bad)
    while True:
        *_, term, trunc, _ = env.step(np.array([2.0], dtype=np.float32))
        if term or trunc:
            break
    with pytest.raises(DataError, match="after the episode ended"):
        env.step(np.array([0.0], dtype=np.float32))
    with pytest.raises(DataError, match="episode 99"):
        env.reset(options={"episode": 99})
    env.close()
    for kw, text in ((dict(opponent="robot"), "opponent"), (dict(gamma_ego=2.0), "gamma_ego"),
                     (dict(gamma_opponent="mean"), "gamma_opponent"),
                     (dict(scenario="NOPE", data_root=str(tmp_path)), "release layout"),
                     (dict(data_root=str(tmp_path)), "together"),
                     (dict(prediction=True, heuristic="none"), "prediction")):
        with pytest.raises(DataError, match=text):
            InteractionEnv(**kw)


def test_a_split_without_a_contested_pair_and_a_root_without_maps(synthetic_dataset,
                                                                  tmp_path):
    import shutil
    with pytest.raises(DataError, match="contested"):
        InteractionEnv(data_root=str(synthetic_dataset), scenario="SYN_Roundabout",
                       max_gap=0.001)
    bare = tmp_path / "bare"
    shutil.copytree(synthetic_dataset, bare)
    shutil.rmtree(bare / "maps")
    with pytest.raises(DataError, match="map"):
        InteractionEnv(data_root=str(bare), scenario="SYN_Roundabout", max_gap=1.0)


def test_the_observation_with_the_predictors_modes():
    env = InteractionEnv(opponent="idm", prediction=True)
    obs, _ = env.reset(seed=0)
    assert obs["prediction"].shape == (6, 5, 4)
    assert np.isclose(obs["prediction"][:, 0, 3].sum(), 1.0, atol=1e-4)  # probabilities
    env.close()


def test_render_gives_a_picture():
    env = InteractionEnv(opponent="idm", render_mode="rgb_array")
    env.reset(seed=0)
    img = env.render()
    assert img.ndim == 3 and img.shape[2] == 3 and img.dtype == np.uint8 and img.std() > 0
    env.close()


def test_pettingzoos_parallel_api_test_passes_and_both_are_agents():
    from pettingzoo.test import parallel_api_test

    from phmcts.env import parallel_env
    env = parallel_env(gammas=(1.0, 0.2))
    parallel_api_test(env, num_cycles=100)
    obs, infos = env.reset(seed=0)
    assert set(obs) == {"leader", "follower"} and infos["follower"]["gamma"] == 0.2
    obs, rewards, terms, truncs, infos = env.step(
        {"leader": np.array([1.0], np.float32), "follower": np.array([-3.0], np.float32)})
    assert rewards["leader"] != rewards["follower"]  # each at its own gamma
    np.testing.assert_allclose(obs["leader"]["other"], obs["follower"]["self"])
    with pytest.raises(DataError, match="no action for follower"):
        env.step({"leader": np.array([0.0], np.float32)})
    with pytest.raises(DataError, match="do not apply"):
        parallel_env(opponent="idm")
    env.close()


@pytest.mark.real
def test_a_group_of_three_as_pettingzoo_agents(interaction_root):
    from pettingzoo.test import parallel_api_test

    from phmcts.env import parallel_env
    env = parallel_env(players=3, gammas=(1.0, 0.5, 0.0), data_root=str(interaction_root),
                       scenario="DR_USA_Roundabout_FT", groups=2)
    assert len(env.entries) == 2 and env.possible_agents == ["first", "second", "third"]
    parallel_api_test(env, num_cycles=30)
    obs, infos = env.reset(seed=0, options={"episode": 1})
    assert obs["first"]["others"].shape == (2, 8)
    ids = infos["first"]["group"]["agent_ids"]
    assert len(set(ids)) == 3 and infos["third"]["gamma"] == 0.0
    # the second's "others" are the first and the third, in group order
    np.testing.assert_allclose(obs["second"]["others"][0], obs["first"]["self"])
    np.testing.assert_allclose(obs["second"]["others"][1], obs["third"]["self"])
    acts = {a: np.array([1.0], np.float32) for a in env.agents}
    _, rewards, *_ = env.step(acts)
    assert len(set(rewards.values())) == 3  # each at its own gamma
    while env.agents:
        *_, infos = env.step({a: np.array([1.0], np.float32) for a in env.agents})
    outcome = next(iter(infos.values()))["outcome"]
    assert set(outcome) == {"first", "second", "third"}
    assert all(o["progress_m"] > 0 for o in outcome.values())
    with pytest.raises(DataError, match="gammas"):
        parallel_env(players=3, gammas=(0.5, 0.5), data_root=str(interaction_root),
                     scenario="DR_USA_Roundabout_FT")
    with pytest.raises(DataError, match="not prediction"):
        parallel_env(players=3, prediction=True, data_root=str(interaction_root),
                     scenario="DR_USA_Roundabout_FT")


def test_a_group_needs_a_dataset_and_players_is_two_or_three():
    from phmcts.env import parallel_env
    with pytest.raises(DataError, match="no group of three"):
        parallel_env(players=3)
    with pytest.raises(DataError, match="players=4"):
        parallel_env(players=4)


def test_bench_env_reports_each_driver(capsys):
    from phmcts.commands.cli import main
    assert main(["bench-env", "--opponents", "idm,log", "--episodes", "1", "--duration", "1",
                 "--json"]) == 0
    doc = __import__("json").loads(capsys.readouterr().out)
    for name in ("idm", "log"):
        d = doc["drivers"][name]
        assert d["episodes"] == 1 and d["steps"] >= 1 and d["steps_per_s"] > 0
        assert d["own_ms_per_step_median"] >= 0
    assert doc["planner_iterations_per_s"] > 0 and "environment" in doc
    assert main(["bench-env", "--opponents", "robot"]) == 2


def test_a_users_predictor_guides_the_ph_mcts_driver():
    """The contract of phmcts.env.predictors: the positions so far (the recorded second
    before the start, then the episode's), the time, who; constant velocity first."""
    from phmcts.env.predictors import constant_velocity
    calls = []

    def mine(xy, t_now, who):
        calls.append((len(xy), who))
        return constant_velocity(xy, t_now, who)
    env = InteractionEnv(opponent="ph-mcts", predictor=mine, prediction=True, **FAST)
    obs, _ = env.reset(seed=0)
    assert obs["prediction"][0, 0, 3] == pytest.approx(1.0)  # one mode, all the mass
    env.step(np.array([0.0], np.float32))
    assert calls and calls[0][0] >= 10 and {w for _, w in calls} <= {0, 1}
    assert max(n for n, _ in calls) > calls[0][0]  # the episode's steps appended
    env.close()
    with pytest.raises(DataError, match="predictor"):
        InteractionEnv(predictor=mine, heuristic="none")


@pytest.mark.parametrize("name", ["constant-speed", "idm", "mcts", "ph-mcts"])
def test_each_baseline_policy_drives_an_episode(name):
    from phmcts.env.policies import play, policy
    env = InteractionEnv(opponent="idm", prediction=name == "ph-mcts", iterations=500,
                         duration_s=1.0)
    steps, term, info = play(env, policy(name), {"episode": 0})
    assert steps >= 1 and info["outcome"]["ego_progress_m"] > 0  # everyone moves off
    env.close()
    with pytest.raises(ValueError, match="unknown policy"):
        policy("teleport")


def test_env_baselines_experiment_quick(synthetic_dataset, tmp_path):
    from phmcts.commands.cli import main
    out = tmp_path / "eb"
    assert main(["experiment", "env-baselines", "--data-root", str(synthetic_dataset),
                 "--scenario", "SYN_Roundabout", "--max-gap", "1.0", "--quick",
                 "--pairs", "1", "--policies", "constant-speed,idm", "--drivers", "idm,log",
                 "--out", str(out)]) == 0
    doc = __import__("json").loads((out / "results.json").read_text())
    cells = doc["summary"]["by_driver"]
    assert set(cells) == {"idm", "log"} and set(cells["idm"]) == {"constant-speed", "idm"}
    assert cells["idm"]["idm"]["ego_realised_reward"]["n"] == 1
    assert (out / "baselines.png").stat().st_size > 5_000
    assert main(["experiment", "env-baselines", "--data-root", str(synthetic_dataset),
                 "--scenario", "SYN_Roundabout", "--policies", "teleport",
                 "--out", str(tmp_path / "bad")]) == 2
    # the predictors' rows: what guides the PH-MCTS driver, scored alike
    out2 = tmp_path / "eb2"
    assert main(["experiment", "env-baselines", "--data-root", str(synthetic_dataset),
                 "--scenario", "SYN_Roundabout", "--max-gap", "1.0", "--quick",
                 "--pairs", "1", "--policies", "constant-speed", "--drivers", "ph-mcts",
                 "--predictors", "learned,noisy-gt,constant-velocity",
                 "--out", str(out2)]) == 0
    rows = __import__("json").loads((out2 / "results.json").read_text())["summary"]["by_driver"]
    assert set(rows) == {"ph-mcts", "ph-mcts (noisy-gt)", "ph-mcts (constant-velocity)"}


def test_the_ppo_example_trains_and_scores_beside_the_baselines(tmp_path):
    """examples/ppo_roundabout.py end to end at a toy size (its figures are the
    example's run, docs/results/env_ppo)."""
    import importlib.util
    from pathlib import Path
    path = Path(__file__).resolve().parents[1] / "examples" / "ppo_roundabout.py"
    spec = importlib.util.spec_from_file_location("ppo_roundabout", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    mod.main(["--timesteps", "64", "--iterations", "300", "--eval-pairs", "1",
              "--out", str(tmp_path)])
    text = (tmp_path / "report.md").read_text()
    for name in ("constant-speed", "idm", "mcts", "ph-mcts", "ppo"):
        assert f"| ph-mcts | {name} |" in text
    assert (tmp_path / "learning_curve.png").stat().st_size > 0
    assert (tmp_path / "ppo.zip").exists()
