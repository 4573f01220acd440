"""The planner as a joint predictor of real drivers: the game's law over the predictor's
joint modes (:mod:`.modes`) and each driver's courtesy from the pair's own past
(:mod:`.courtesy`).
"""

from .. import _lazy_api

__getattr__, __all__ = _lazy_api(__name__, {
    "game_joint": "modes", "mode_egoism": "modes", "RATIONALITY": "modes",
    "cover": "modes", "joint_modes": "modes", "Present": "modes",
    "PastWindow": "courtesy", "courtesy_posterior": "courtesy",
})
