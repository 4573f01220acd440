"""A plan's value in the game: against the opponent's exact best response, the
Stackelberg value (:mod:`.best_response`), and against best-responding followers in the
game of M agents (:mod:`.group_value`).
"""

from .. import _lazy_api

__getattr__, __all__ = _lazy_api(__name__, {
    "BestResponse": "best_response", "best_response": "best_response",
    "stackelberg_value": "best_response",
    "FollowerValue": "group_value", "follower_value": "group_value",
})
