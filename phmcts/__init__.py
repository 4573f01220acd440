"""The composition root: where the predictor (``models``) and the planner (``planner``),
which never import each other, are wired together over the data layer (``data``).

Its rooms, each ``__init__`` a public API (imported on first use), on floors that import
only downwards (tested):

1. :mod:`phmcts.wiring` — predictor-to-planner adapters, scene sources, pair selection,
   planning a mined scene or group, the one closed loop a job runs, the online
   calibration, the flags' vocabulary and the results' provenance;
2. :mod:`phmcts.env` — the Gymnasium and PettingZoo environments (the only room that
   imports gymnasium);
3. :mod:`phmcts.experiments` — ``phmcts experiment``: each experiment a module, the
   runner, journal, shards and Ray;
4. :mod:`phmcts.law` — the learned opponent law's tooling (``train-law``,
   ``evaluate-law``);
5. :mod:`phmcts.commands` — the command line (``phmcts = phmcts.commands.cli:main``).
"""

from planner import _lazy_api  # noqa: F401  (the rooms' lazy public APIs)

ROOMS = ("wiring", "env", "experiments", "law", "commands")
"""The rooms by floor, lowest first: a room imports only rooms before it."""
