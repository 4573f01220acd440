"""The planner as a joint predictor of real drivers: the game's law over the predictor's
joint modes (:mod:`.modes`), each driver's courtesy from the pair's own past
(:mod:`.courtesy`), the game over a case's joint modes (:mod:`.rescore`) and the pair
game inside a case with its readings for a learned head (:mod:`.case_pairs`).
"""

from .. import _lazy_api

__getattr__, __all__ = _lazy_api(__name__, {
    "game_joint": "modes", "mode_egoism": "modes", "RATIONALITY": "modes",
    "cover": "modes", "joint_modes": "modes", "Present": "modes",
    "PastWindow": "courtesy", "courtesy_posterior": "courtesy",
    "game_select": "rescore", "game_repair": "rescore", "game_weights": "rescore",
    "grid_egoism": "rescore", "game_pairs": "case_pairs", "mode_readings": "case_pairs",
    "interacting_pairs": "case_pairs",
})
