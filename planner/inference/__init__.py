"""The courtesy inference, the paper's Algorithm 3 (:mod:`.inference`), and the
opponent's law of its first action as plain arrays: the game's features, the probe, the
learned law's callback and the label searches (:mod:`.law`), the probe search a
learned law reads (:mod:`.probing`).
"""

from .. import _lazy_api

__getattr__, __all__ = _lazy_api(__name__, {
    "InferenceConfig": "inference", "GammaEstimator": "inference",
    "LAW_SOURCES": "inference",
    "OpponentLaw": "law", "LawDecision": "law", "law_features": "law",
    "law_decision": "law", "first_move": "law",
    "probe": "probing", "probe_block": "probing", "gamma_inputs": "probing",
})
