"""The closed loops: both agents planned every step with the ego's inference
(:mod:`.closed_loop`), its recorder and outcome (:mod:`.sim_record`), the replayed
traffic (:mod:`.loop_traffic`) and the loop of M agents (:mod:`.group_loop`).
"""

from .. import _lazy_api

__getattr__, __all__ = _lazy_api(__name__, {
    "SimConfig": "closed_loop", "LoopHeuristic": "closed_loop",
    "GameState": "closed_loop", "simulate": "closed_loop",
    "SimResult": "sim_record", "Outcome": "sim_record", "Recorder": "sim_record",
    "loop_joint": "sim_record",
    "LoopTraffic": "loop_traffic",
    "GroupHeuristic": "group_loop", "GroupSimResult": "group_loop",
    "simulate_group": "group_loop",
})
