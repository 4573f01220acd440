"""A learned policy in the environment: PPO on the synthetic roundabout against the
PH-MCTS driver (issue 46, item 5).

    pip install -c constraints.txt -e '.[rl]'
    python examples/ppo_roundabout.py --timesteps 40000 --out docs/results/env_ppo

Trains stable-baselines3's PPO (an MLP on the flattened observation, the action rescaled
to [-1, 1]) on ``phmcts/Interaction-v0``'s default: the embedded synthetic roundabout's
eight contested scenes, the other car the PH-MCTS driver at gamma 0.5 knowing the
controlled car's 0.5, 0.1 s steps, 8 s episodes. Then it scores the trained policy beside
the environment's baselines (constant speed, IDM, MCTS, PH-MCTS: ``experiment
env-baselines``' policies, its record and its table) on scenes it never trained on: the
validation files of the synthetic family's layout of the same geometry
(``SYN_Roundabout_R20_A4``, other draws of traffic and starts), the same loop seed for
every policy in an episode, so the rows are paired. Writes ``learning_curve.png``,
``report.md``, ``results.json`` and the model (``ppo.zip``) under ``--out``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np


def parse(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--timesteps", type=int, default=40000, help="environment steps")
    p.add_argument("--out", default="runs/env_ppo")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--iterations", type=int, default=30000, help="per PH-MCTS plan")
    p.add_argument("--eval-scenario", default="SYN_Roundabout_R20_A4")
    p.add_argument("--eval-pairs", type=int, default=8)
    p.add_argument("--model", metavar="ZIP", help="score this trained model (its curve.json "
                   "beside it) instead of training one")
    return p.parse_args(argv)


def make_env(iterations: int, seed: int):
    """The training environment: the default scenes, flattened, the action in [-1, 1],
    each episode's return logged (sb3's ``Monitor``)."""
    import gymnasium as gym
    from gymnasium.wrappers import FlattenObservation, RescaleAction
    from stable_baselines3.common.monitor import Monitor

    import phmcts.env  # noqa: F401  (registers phmcts/Interaction-v0)
    env = gym.make("phmcts/Interaction-v0", iterations=iterations)
    env = Monitor(RescaleAction(FlattenObservation(env), -1.0, 1.0))
    env.reset(seed=seed)
    return env


def train(args):
    """``(model, curve)``: the trained PPO and ``[(timestep, episode return)]``."""
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback
    from tqdm import tqdm

    class Curve(BaseCallback):
        def _on_training_start(self) -> None:
            self.points, self.bar = [], tqdm(total=args.timesteps, desc="PPO", unit="step")

        def _on_step(self) -> bool:
            self.bar.update(1)
            for info in self.locals["infos"]:
                if "episode" in info:
                    self.points.append((self.num_timesteps, float(info["episode"]["r"])))
            return True

    torch.set_num_threads(1)
    model = PPO("MlpPolicy", make_env(args.iterations, args.seed), n_steps=1024,
                batch_size=64, seed=args.seed, device="cpu", verbose=0)
    cb = Curve()
    model.learn(total_timesteps=args.timesteps, callback=cb)
    cb.bar.close()
    return model, cb.points


def ppo_policy(model, env):
    """``act(env, obs)`` of the trained model on an unwrapped environment: the observation
    flattened, the action mapped back from [-1, 1] to the Box."""
    from gymnasium import spaces
    lo, hi = float(env.action_space.low[0]), float(env.action_space.high[0])

    def act(env, obs):
        x, _ = model.predict(spaces.flatten(env.observation_space, obs), deterministic=True)
        return np.array([lo + (float(x[0]) + 1) / 2 * (hi - lo)], np.float32)
    return act


def evaluate(args, model) -> list[dict]:
    """Every policy on every held-out episode (the same loop seed per episode)."""
    from phmcts.env import InteractionEnv
    from phmcts.env.policies import POLICIES, play, policy
    from phmcts.experiments.env_baselines import episode_record
    from tqdm import tqdm
    records = []
    for name in (*POLICIES, "ppo"):
        env = InteractionEnv(scenario=args.eval_scenario, split="val", pairs=args.eval_pairs,
                             iterations=args.iterations, prediction=name == "ph-mcts")
        act = ppo_policy(model, env) if name == "ppo" else policy(name)
        for i in tqdm(range(len(env.catalogue.pairs)), desc=name, unit="episode"):
            t0 = time.perf_counter()
            steps, term, info = play(env, act, {"episode": i, "loop_seed": i})
            records.append({"pair_index": i, "policy": name, "driver": "ph-mcts",
                            **episode_record(steps, term, info),
                            "wall_time_s": round(time.perf_counter() - t0, 3)})
        env.close()
    return records


def plot_curve(points, ax=None):
    """Each training episode's return against the steps trained, and its running mean
    over 25 episodes."""
    import matplotlib.pyplot as plt
    if ax is None:
        _, ax = plt.subplots(figsize=(6, 3.5))
    t, r = (np.array(v) for v in zip(*points))
    ax.plot(t, r, ".", ms=2, alpha=0.4, label="episode")
    w = min(25, len(r))
    ax.plot(t[w - 1:], np.convolve(r, np.ones(w) / w, "valid"), label=f"mean of {w}")
    ax.set_xlabel("environment steps")
    ax.set_ylabel("episode return (game reward)")
    ax.legend(fontsize=8)
    return ax.figure


def trained(args, out: Path):
    """``(model, curve, training wall s)``: trained now (model and curve saved under
    ``out`` at once), or ``--model``'s with the curve saved beside it."""
    if args.model:
        from stable_baselines3 import PPO
        saved = json.loads((Path(args.model).parent / "curve.json").read_text())
        args.timesteps = saved["timesteps"]
        return PPO.load(args.model, device="cpu"), saved["curve"], saved["train_wall_s"]
    t0 = time.perf_counter()
    model, points = train(args)
    train_s = time.perf_counter() - t0
    model.save(out / "ppo.zip")
    (out / "curve.json").write_text(json.dumps({"curve": points, "train_wall_s": train_s,
                                                 "timesteps": args.timesteps}))
    return model, points, train_s


def main(argv=None) -> None:
    from data.plotting import save
    from phmcts.experiments.env_baselines import aggregate, table_lines
    args = parse(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    model, points, train_s = trained(args, out)
    save(plot_curve(points), out / "learning_curve.png")
    records = evaluate(args, model)
    summary = aggregate(records, {"policies": ["constant-speed", "idm", "mcts", "ph-mcts",
                                               "ppo"]})
    doc = {"args": vars(args), "train_wall_s": round(train_s, 1), "curve": points,
           "records": records, "summary": summary}
    (out / "results.json").write_text(json.dumps(doc, indent=1))
    first, last = (np.mean([r for _, r in points[s]]) for s in (slice(0, 25), slice(-25, None)))
    text = "\n".join([
        "# PPO in the environment", "",
        f"Command: `python examples/ppo_roundabout.py --timesteps {args.timesteps} "
        f"--out {args.out}`" + (f" (scored: `--model {args.model}`)" if args.model else ""),
        "",
        f"Trained {args.timesteps} steps ({len(points)} episodes) in {train_s / 60:.1f} min "
        f"on one core; mean return of the first 25 episodes {first:.2f}, of the last 25 "
        f"{last:.2f}. Scored on {len(records) // 5} held-out episodes of "
        f"{args.eval_scenario} (validation files) against the PH-MCTS driver; mean ± 95% "
        "over episodes.", "", *table_lines(summary["by_driver"]), "",
        "![learning curve](learning_curve.png)", ""])
    (out / "report.md").write_text(text)
    print(text)


if __name__ == "__main__":
    main()
