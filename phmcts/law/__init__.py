"""The learned opponent law's tooling: the labelling loops and their parts
(:mod:`.labels`), the law's scores against the search's and the reference
(:mod:`.scores`), its calibration figure (:mod:`.plot`) and the commands ``train-law``
(:mod:`.train_cmd`) and ``evaluate-law`` (:mod:`.evaluate_cmd`). See docs/law.md."""

from .. import _lazy_api

__getattr__, __all__ = _lazy_api(__name__, {
    "Labeller": "labels", "jobs_for": "labels", "run_label_job": "labels",
    "load_parts": "labels",
    "search_law": "scores", "law_scores": "scores", "run_law_job": "scores",
    "plot_calibration": "plot",
    "add_train_law": "train_cmd", "cmd_train_law": "train_cmd",
    "add_evaluate_law": "evaluate_cmd", "cmd_evaluate_law": "evaluate_cmd",
})
