"""The closed loops: one skeleton and heuristic vocabulary (:mod:`.skeleton`), the pair
with the ego's inference (:mod:`.closed_loop`), the loop of M agents (:mod:`.group_loop`),
their one recorder, outcome and result (:mod:`.sim_record`) and the replayed traffic
(:mod:`.loop_traffic`).
"""

from .. import _lazy_api

__getattr__, __all__ = _lazy_api(__name__, {
    "SimConfig": "closed_loop", "GameState": "closed_loop", "simulate": "closed_loop",
    "LoopHeuristic": "skeleton", "run_steps": "skeleton", "plan_view": "skeleton",
    "SimResult": "sim_record", "Outcome": "sim_record", "Recorder": "sim_record",
    "loop_joint": "sim_record",
    "LoopTraffic": "loop_traffic",
    "simulate_group": "group_loop",
})
