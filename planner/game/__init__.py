"""The game of M agents: its configuration (:mod:`.config`), motion (:mod:`.dynamics`),
the safety constraints (:mod:`.safety`), the turns' speed envelope (:mod:`.curves`), the
traffic's reach (:mod:`.traffic`), the
compiled game and its rewards (:mod:`.game`), confidence ranges from a prediction
(:mod:`.ranges`) and whether a scene holds a game (:mod:`.coupling`).
"""

from .. import _lazy_api

__getattr__, __all__ = _lazy_api(__name__, {
    "PlannerConfig": "config", "RewardConfig": "config", "PRESETS": "config",
    "HEURISTICS": "config",
    "advance": "dynamics", "pose": "dynamics", "uniform_path": "dynamics",
    "speed_envelope": "curves", "curve_speeds": "curves",
    "Agent": "game", "GameArrays": "game", "game_arrays": "game", "rewards": "game",
    "Ranges": "ranges", "ranges_from_prediction": "ranges",
    "pair_clear": "safety", "agent_clear": "safety", "step_clear": "safety", "move_clear": "safety",
    "TrafficArrays": "traffic", "traffic_arrays": "traffic", "no_traffic": "traffic",
    "Coupling": "coupling",
})
