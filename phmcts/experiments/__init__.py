"""``phmcts experiment``: each experiment a module (:data:`.cli.EXPERIMENTS`), the
runner (:mod:`.cli`), sharding, workers and intervals
(:mod:`.common`), the journal and validated results (:mod:`.store`) and Ray tasks
(:mod:`.ray_backend`)."""

from .. import _lazy_api

__getattr__, __all__ = _lazy_api(__name__, {
    "EXPERIMENTS": "cli", "add_experiment": "cli",
    "run_jobs": "common", "mean_ci": "common", "ci_text": "common",
    "Journal": "store", "load_results": "store", "write_json": "store",
})
