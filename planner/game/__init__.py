"""The game: its configuration (:mod:`.config`), motion (:mod:`.dynamics`), the
safety constraints (:mod:`.safety`), the traffic's reach (:mod:`.traffic`), the pair's
compiled arrays and confidence ranges (:mod:`.game`), the game of M agents
(:mod:`.group_game`) and whether a scene holds a game (:mod:`.coupling`).
"""

from .. import _lazy_api

__getattr__, __all__ = _lazy_api(__name__, {
    "PlannerConfig": "config", "RewardConfig": "config", "PRESETS": "config",
    "HEURISTICS": "config",
    "advance": "dynamics", "pose": "dynamics", "uniform_path": "dynamics",
    "Agent": "game", "Ranges": "game", "GameArrays": "game", "game_arrays": "game",
    "ranges_from_prediction": "game",
    "GroupArrays": "group_game", "GroupGuide": "group_game", "group_arrays": "group_game",
    "group_guide": "group_game",
    "pair_step_safe": "safety", "joint_step_safe": "safety", "traffic_safe": "safety",
    "TrafficArrays": "traffic", "traffic_arrays": "traffic", "no_traffic": "traffic",
    "Coupling": "coupling",
})
