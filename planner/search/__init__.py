"""The search of the game of M agents: the tree's arrays (:mod:`.tree`), the paper's
Algorithms 1-2 (:mod:`.mcts`), roll-out, reward and replay (:mod:`.rollout`), the
search's generator (:mod:`.rng`), running a search (:mod:`.search`), plan extraction and
per-action statistics (:mod:`.extraction`) and the planning methods, PH-MCTS, general
MCTS and IBR (:mod:`.plan`). The functions ``search`` and ``plan`` share their modules'
names, so they are imported from those modules (``from planner.search.plan import
plan``).
"""

from .. import _lazy_api

__getattr__, __all__ = _lazy_api(__name__, {
    "TreeArrays": "tree", "SearchParams": "tree", "GuideArrays": "tree",
    "Tree": "search", "search_params": "search", "guide_arrays": "search",
    "ActionStats": "extraction", "action_stats": "extraction", "extract": "extraction",
    "replay": "extraction", "node_after": "extraction",
    "Plan": "plan", "action_indices": "plan",
})
