"""The wiring of predictor and planner: the one predictor-to-planner adapter and the
shipped checkpoints (:mod:`.adapters`), scene sources (:mod:`.sources`; synthetic
layouts by name, :mod:`.synth_sources`), pair selection (:mod:`.pairs`), planning a
mined scene (:mod:`.planning`) or group (:mod:`.group_planning`), one job's closed loop
(:mod:`.loops`), the loop's online calibration (:mod:`.online`), a pair's joint
prediction (:mod:`.joint_eval`), the vocabulary every parser uses (:mod:`.vocabulary`)
and what a result was computed on (:mod:`.provenance`)."""

from .. import _lazy_api

__getattr__, __all__ = _lazy_api(__name__, {
    "DEFAULT_CHECKPOINT": "adapters", "DEFAULT_LAW": "adapters",
    "predictor_for": "adapters", "loop_heuristic": "adapters",
    "FileData": "sources", "load_file": "sources", "synthetic_scene": "sources",
    "synthetic_file": "sources", "scene_of": "sources", "mined": "sources",
    "parse_scenarios": "synth_sources", "roots_of": "synth_sources",
    "select_pairs": "pairs", "round_robin": "pairs", "pair_from_json": "pairs",
    "file_data": "pairs", "scene_for": "pairs",
    "ScenePlan": "planning", "plan_scene": "planning", "planner_config": "planning",
    "loop_traffic": "planning",
    "groups_of": "group_planning", "group_scene_of": "group_planning",
    "group_agents": "group_planning",
    "LoopSetup": "loops", "LoopRun": "loops", "contested_pairs": "loops",
    "loop_setup": "loops", "run_loop": "loops",
    "LoopCalibration": "online", "loop_calibration": "online",
    "pair_window": "joint_eval", "joint_of": "joint_eval",
    "choices": "vocabulary", "from_flags": "vocabulary",
    "environment": "provenance", "version_text": "provenance",
})
