"""The courtesy inference, the paper's Algorithm 3 (:mod:`.inference`), the one interface
of its laws of the opponent's first action (:mod:`.sources`), and the
opponent's law of its first action as plain arrays: the game's features, the probe, the
learned law's callback and the label searches (:mod:`.law`), the probe search a
learned law reads (:mod:`.probing`).
"""

from .. import _lazy_api

__getattr__, __all__ = _lazy_api(__name__, {
    "InferenceConfig": "inference", "GammaEstimator": "inference",
    "LAW_SOURCES": "inference", "RankLaw": "inference",
    "LawSource": "sources", "OpponentGame": "sources", "law_source": "sources",
    "OpponentLaw": "law", "LawDecision": "law", "law_features": "law",
    "law_decision": "law", "first_move": "law",
    "BELIEFS": "belief", "FixedBelief": "belief", "belief": "belief", "prior_mean": "belief",
    "probe": "probing", "probe_block": "probing", "gamma_inputs": "probing",
})
