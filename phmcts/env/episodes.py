"""Where the environment's episodes come from, and how one starts (issue 46).

An episode is a contested pair's start (:func:`phmcts.wiring.loops.contested_pairs`,
the experiments' own selection: the free-drive gap at most ``max_gap``) of one of three
sources, all read from a folder in the release layout:

* no ``data_root`` and no ``scenario``: the embedded synthetic roundabout, its contested
  variant (:func:`phmcts.wiring.sources.synthetic_file`, generator seeds ``0 .. SYNTHETIC_FILES -
  1``, each a file of scenario ``SYN_Roundabout``), written to a temporary folder;
* ``scenario`` a layout of the synthetic family (:mod:`data.synth_layouts`), written
  likewise;
* ``data_root`` and ``scenario``: the dataset's, from the ``split``'s files.

:func:`start` sets up the loop of an episode as the experiments set up theirs
(:func:`phmcts.wiring.loops.loop_setup`) and starts it with the controlled car
driven from outside (:func:`planner.loop.closed_loop.start_loop`).
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
import weakref

from data.errors import DataError

SYNTHETIC_FILES = 8


class Catalogue:
    """The contested pairs an environment draws its episodes from (module docstring);
    ``root`` the folder they are read from (a temporary one for synthetic scenes,
    removed by :meth:`close`)."""

    def __init__(self, data_root: str | None, scenario: str | None, split: str,
                 pairs, max_gap: float) -> None:
        from data.synth_layouts import LAYOUTS
        self._tmp = None
        if data_root is None and scenario is None:
            self.root, scenario = self._synthetic_default(), "SYN_Roundabout"
            split = "all"
        elif scenario in LAYOUTS:
            from ..wiring.synth_sources import roots_of
            self.root = roots_of(None, (scenario,), self._temporary())[0][0]
        elif data_root is None or scenario is None:
            raise DataError("the environment needs data_root and scenario together (or "
                            "neither: the synthetic roundabout; or a synthetic layout's "
                            "scenario alone)")
        else:
            self.root = str(data_root)
        self.scenario, self.split = scenario, split
        try:
            self._check_map()
            self.pairs = self._select(pairs, max_gap)
        except BaseException:
            self.close()
            raise

    def _synthetic_default(self) -> str:
        from ..wiring.sources import synthetic_scene
        self._temporary()
        for seed in range(SYNTHETIC_FILES):
            synthetic_scene(seed, contested=True).write(self._tmp, seed)
        return self._tmp

    def _temporary(self) -> str:
        """A temporary folder for written scenes, removed by :meth:`close` or, if the
        environment is never closed, when the catalogue is collected."""
        self._tmp = tempfile.mkdtemp(prefix="phmcts-env-")
        self._finalizer = weakref.finalize(self, shutil.rmtree, self._tmp, True)
        return self._tmp

    def _check_map(self) -> None:
        """The scenario's map must be there: the rules of way, the stop lines and the
        turns' speed envelope come from it (without one the loop would fall back to
        first come, first served without saying so)."""
        from data.dataset import Dataset
        ds = Dataset.open(self.root)
        ds.check_scenario(self.scenario)
        if ds.map_path(self.scenario) is None:
            raise DataError(f"no map {self.scenario}.osm under {self.root}/maps: the "
                            "environment needs the scenario's map (its right of way, "
                            "stop lines and lanes)")

    def _select(self, pairs, max_gap: float) -> list[dict]:
        """Up to ``pairs`` contested pairs (at least one, else one line saying so), or
        ``pairs`` itself where it is a list of them (as the experiments pick them)."""
        from ..wiring.loops import contested_pairs
        if isinstance(pairs, (list, tuple)):
            if not pairs or not all(isinstance(p, dict) and "file" in p for p in pairs):
                raise DataError("pairs= takes a count or a list of mined pairs (dicts)")
            return list(pairs)
        ns = argparse.Namespace(data_root=self.root, scenario=self.scenario,
                                split=self.split, pairs=pairs, max_gap=max_gap)
        return contested_pairs(ns, strict=False)

    def pick(self, rng, options: dict | None) -> int:
        """The episode's pair: ``options["episode"]`` (an index into :attr:`pairs`), or
        ``options["file"]`` with ``options.get("pair", 0)`` (the file's ``pair``-th
        contested pair), or one drawn from ``rng``."""
        options = options or {}
        if "episode" in options:
            i = int(options["episode"])
            if not 0 <= i < len(self.pairs):
                raise DataError(f"episode {i} is not among the {len(self.pairs)} episodes")
            return i
        if "file" in options:
            mine = [i for i, p in enumerate(self.pairs) if p["file"] == int(options["file"])]
            k = int(options.get("pair", 0))
            if not 0 <= k < len(mine):
                raise DataError(f"file {int(options['file'])} has {len(mine)} contested "
                                f"pair(s) among the episodes; pair {k} is not one")
            return mine[k]
        return int(rng.integers(len(self.pairs)))

    def close(self) -> None:
        if self._tmp is not None:
            self._finalizer()  # (removes the folder, once)
            self._tmp = None


def start(cat: Catalogue, index: int, sim, heuristic, job: dict, world: bool,
          policy, opponent_policy=None):
    """The episode's loop: ``(setup, body, stepper)`` with the controlled car driven by
    ``policy(k, st)`` (and the other by ``opponent_policy``, if given); ``heuristic``: a
    name of :data:`planner.game.config.HEURISTICS` or a user's predictor
    (:mod:`phmcts.env.predictors`), which guides instead of the ensemble; ``job``: the
    roles, gammas, seed, checkpoint and traffic view of
    :func:`phmcts.wiring.loops.loop_setup`; ``world``: whether the recorded
    vehicles are in the world (else none, whatever the view)."""
    from planner.loop.closed_loop import start_loop, stepper
    from planner.loop.loop_traffic import LoopTraffic

    from ..wiring.loops import loop_setup
    named = not callable(heuristic)
    u = loop_setup(job | {"pair": cat.pairs[index], "pair_index": index,
                          "data_root": cat.root}, sim, heuristic if named else "none")
    if not named:  # (set up without the ensemble, then guided by the user's predictor)
        from .predictors import as_heuristic
        u = u._replace(heuristic=as_heuristic(heuristic, u.scene))
    traffic = u.traffic if world else LoopTraffic()
    ego, opp = u.agents
    body, st = start_loop(ego, opp, (u.scene.ego.s_ip, u.scene.opponent.s_ip), u.cfg, sim,
                          u.heuristic, u.seed, traffic, replay=u.replay, idm=u.idm,
                          ego_policy=policy, opponent_policy=opponent_policy)
    return u, body, stepper(body, st)
