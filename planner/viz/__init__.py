"""Plots of plans, searches, closed loops and joint modes (headless; each takes an optional
``ax`` and never shows).
"""

from .. import _lazy_api

__getattr__, __all__ = _lazy_api(__name__, {
    "plot_plan_map": "plot", "plot_group_plan": "plot", "plot_search": "plot",
    "plot_closed_loop": "sim_plot", "plot_group_loop": "sim_plot", "animate": "sim_plot",
    "plot_joint_modes": "joint_plot",
})
