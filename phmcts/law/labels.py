"""The learned law's training data, from the planner's own searches (``phmcts train-law``).

A *job* is one closed loop (:func:`planner.loop.simulate`, the learned heuristic)
from a contested pair's start, for one gamma pair: one of the three presets (in turn
over the pairs) and ``random_pairs`` pairs drawn uniformly from ``[0, 1]^2``, with the
planners' view of the traffic ``none`` or ``predicted`` (alternating over a pair's
jobs). In the first round the ego plans with the prior's mean for the opponent
(:class:`UniformLaw`: no observation moves it, and only the probe search is paid for);
in a relabelling round it infers with the previous round's learned law, so the states
are those the learned loop visits (the state shift DAgger corrects). Every state's
features hold the probe (``probe_iterations``, :func:`planner.inference.probe_block`). The
states are labelled by:

* at every step, the loop's own opponent: its first action at its true gamma (a search
  it made anyway);
* at every ``label_every``-th step, ``extra`` searches of the opponent's own game at
  gammas drawn uniformly from [0, 1], each with a seed of its own, storing the first
  action taken and the first move's :class:`~planner.search.ActionStats` (visits,
  mean egoisms, their errors); consecutive states 0.1 s apart are nearly the same game,
  so the searches are spread over more loops instead;
* at every ``twin_every``-th step (a multiple of ``label_every``), a second seed at the
  last extra gamma: the two searches' agreement ``sum_a p_a^2`` bounds the targets'
  noise (:func:`noise_floor`).

Each job writes its rows to ``<work>/r<round>/job<k>.npz`` (atomically), so a killed
run resumes where it stopped.
"""

from __future__ import annotations

import time
import zipfile
from dataclasses import replace
from pathlib import Path

import numpy as np

from data.outputs import write_atomic
from planner.game.config import PRESETS

ROW_FIELDS = ("x", "gamma", "gamma_ego", "action", "twin", "visits", "opp", "ego",
              "opp_se", "ego_se", "step")


def jobs_for(pairs: list[dict], round_: int, random_pairs: int, seed: int, base: dict
             ) -> list[dict]:
    """The round's jobs: per pair one preset's gamma pair (the presets in turn over the
    pairs and rounds) and ``random_pairs`` drawn ones (a ``Generator`` seeded by
    ``seed``, the round and the pair), traffic alternating ``none`` / ``predicted``."""
    jobs, presets = [], list(PRESETS.values())
    for i, p in enumerate(pairs):
        rng = np.random.default_rng([seed, round_, i])
        gp = [presets[(i + round_) % len(presets)]] + [
            tuple(np.round(rng.uniform(size=2), 3)) for _ in range(random_pairs)]
        for j, (ge, go) in enumerate(gp):
            jobs.append(base | {"pair": p, "data_root": p.get("data_root", base.get(
                                "data_root")), "pair_index": i, "round": round_,
                                "gamma_ego": float(ge), "gamma_opponent": float(go),
                                "traffic": ("none", "predicted")[(i + j) % 2],
                                "seed": int(rng.integers(1 << 30))})
    for k, job in enumerate(jobs):
        job["job_index"] = k
    return jobs


def part_path(work: Path, job: dict) -> Path:
    return Path(work) / f"r{job['round']}" / f"job{job['job_index']:05d}.npz"


class Labeller:
    """The :class:`planner.loop.closed_loop.StateHook` that labels a loop's states."""

    def __init__(self, job: dict, cfg, rng: np.random.Generator) -> None:
        self.job, self.cfg, self.rng = job, cfg, rng
        self.rows = {k: [] for k in ROW_FIELDS}

    def _row(self, state, gamma, action, twin, stats) -> None:
        a = self.cfg.n_actions
        nan = np.full(a, np.nan)
        vals = (nan,) * 5 if stats is None else (stats.visits, stats.opp, stats.ego,
                                                 stats.opp_se, stats.ego_se)
        for k, v in zip(ROW_FIELDS, (state.features, gamma, self.job["gamma_ego"], action,
                                     twin, *vals, state.k)):
            self.rows[k].append(v)

    def _search(self, state, gamma: float, d: int):
        from planner.inference.law import first_move
        seed = 9_000_000 + self.job["seed"] % 100_000 * 10_000 + state.k * 10 + d
        return first_move(state.ego, replace(state.opponent, gamma=gamma), self.cfg,
                          state.ranges, self.job["iterations"], seed, state.obstacles,
                          state.t_root)

    def __call__(self, state) -> None:
        self._row(state, self.job["gamma_opponent"], state.action, -1, None)
        if state.k % self.job["label_every"]:
            return
        for d in range(self.job["extra"]):
            g = float(self.rng.uniform())
            j, stats = self._search(state, g, d)
            twin = -1
            if d == self.job["extra"] - 1 and state.k % self.job["twin_every"] == 0:
                twin = self._search(state, g, 9)[0]
            self._row(state, g, j, twin, stats)

    def arrays(self) -> dict:
        return {k: np.asarray(v) for k, v in self.rows.items()}


class UniformLaw:
    """The :class:`planner.inference.OpponentLaw` that tells nothing: every action alike for
    every candidate (the estimate stays the prior's mean); its probe is run all the same,
    so that the round's states carry the features a probed law reads."""

    def __init__(self, probe_iterations: int = 0) -> None:
        self.probe_iterations = probe_iterations

    def __call__(self, features: np.ndarray, gammas: np.ndarray, gamma_ego: float
                 ) -> np.ndarray:
        return np.full((len(gammas), 6), 1.0 / 6)


def run_label_job(job: dict) -> dict:
    """Runs one job's loop with its labeller (the loop of ``experiment closed-loop``,
    :func:`~phmcts.wiring.loops.run_loop`, with the job's own loop seed) and
    writes its part (see the module docstring); returns ``{"rows", "steps", "wall_s"}``."""
    from planner.loop.closed_loop import SimConfig
    from planner.game.config import PlannerConfig
    from planner.inference.inference import InferenceConfig

    from ..wiring import adapters
    from ..wiring.loops import run_loop
    t0 = time.perf_counter()
    probe_n = job.get("probe_iterations", 0)
    law = adapters.opponent_law(job["law"]) if job["law"] else UniformLaw(probe_n)
    if law.probe_iterations != probe_n:
        raise ValueError(f"the round's law probes with {law.probe_iterations} iterations, "
                         f"the job with {probe_n}")
    sim = SimConfig(duration_s=job["duration_s"], iterations=job["iterations"],
                    inference=InferenceConfig(law="learned"))
    cfg = PlannerConfig()
    assert cfg.n_actions == 6  # UniformLaw's
    lab = Labeller(job, cfg, np.random.default_rng([job["seed"], 7]))
    res = run_loop(job | {"loop_seed": job["seed"] % 1_000_003}, sim, "learned", law=law,
                   on_state=lab).res
    rows = lab.arrays()
    write_atomic(part_path(Path(job["work"]), job),
                 lambda tmp: np.savez_compressed(tmp, **rows))
    return {"rows": int(len(rows["action"])), "steps": int(len(res.t) - 1),
            "wall_s": time.perf_counter() - t0}


def part_ok(work: Path, job: dict) -> bool:
    """Whether ``job``'s part is there and whole (every row field, of one length); a
    damaged one (a kill mid-write on another file system, a truncated copy) is removed,
    so that ``--resume`` runs its loop again instead of failing on it."""
    path = part_path(work, job)
    if not path.exists():
        return False
    try:
        with np.load(path) as z:
            n = {len(z[k]) for k in ROW_FIELDS}
        if len(n) == 1:
            return True
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile):
        pass
    path.unlink(missing_ok=True)
    return False


def load_parts(work: Path, jobs: list[dict]) -> dict:
    """All rows of the jobs' parts, with ``group`` (the job's index over all rounds)."""
    out = {k: [] for k in ROW_FIELDS + ("group",)}
    for job in jobs:
        with np.load(part_path(work, job)) as z:
            n = len(z["action"])
            for k in ROW_FIELDS:
                out[k].append(z[k])
            out["group"].append(np.full(n, job["round"] * 100_000 + job["job_index"]))
    return {k: np.concatenate(v) for k, v in out.items()}


def counts_of(rows: dict, n_actions: int) -> np.ndarray:
    """``[R, A]``: each row's searches' first actions (the twin's added)."""
    c = np.zeros((len(rows["action"]), n_actions))
    c[np.arange(len(c)), rows["action"]] += 1
    tw = rows["twin"] >= 0
    c[np.flatnonzero(tw), rows["twin"][tw]] += 1
    return c


def noise_floor(rows: dict) -> dict:
    """How often two seeds of one search agree (``sum_a p_a^2`` averaged over the
    twinned rows) and ``-log`` of it: a lower bound on the nats per observation that
    even the exact law over seeds scores (the collision entropy is at most the
    Shannon entropy)."""
    tw = rows["twin"] >= 0
    if not tw.any():
        return {"twins": 0, "agreement": None, "nats_lower_bound": None}
    agree = float(np.mean(rows["action"][tw] == rows["twin"][tw]))
    return {"twins": int(tw.sum()), "agreement": round(agree, 4),
            "nats_lower_bound": round(float(-np.log(max(agree, 1e-9))), 4)}
