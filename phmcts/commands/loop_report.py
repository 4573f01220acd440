"""What every closed-loop command (``simulate``, two agents or a group) reports alike."""

from __future__ import annotations


def loop_summary(args, wall: float, timing: dict, traffic, outcome: dict,
                 contacts: bool = False) -> dict:
    """The fields every closed loop's ``--json`` shares: wall time, heuristic, timing
    and the replayed traffic with its collisions (``contacts``: each contact too)."""
    keys = ("traffic_collisions", "traffic_collisions_at_fault") + (
        ("traffic_contacts",) if contacts else ())
    return {"wall_time_s": round(wall, 3), "heuristic": args.heuristic, "timing": timing,
            "traffic_source": args.traffic, "traffic": traffic.vehicles,
            **{k: outcome[k] for k in keys}}


def print_traffic(doc: dict) -> None:
    print(f"traffic ({doc['traffic_source']}): {doc['traffic']} recorded vehicles replayed, "
          f"{doc['traffic_collisions']} collisions with them "
          f"({doc['traffic_collisions_at_fault']} at fault: neither from behind nor "
          "standing)")


def seconds(x) -> str:
    """A printed time: ``2.4 s`` (one decimal, the loop's 0.1 s step), or ``never``."""
    return "never" if x is None else f"{x:.1f} s"


def print_outcome(doc: dict) -> None:
    """The pair's outcome (:func:`planner.loop.outcomes.pair_outcome`) in two lines."""
    held = f" {doc['held_gamma']}" if doc.get("held_gamma") is not None else ""
    print(f"belief {doc['belief']}{held}; welfare {doc['welfare']:.2f}, least time to "
          f"collision {seconds(doc['min_ttc_s'])}")
    for who in ("ego", "opponent"):
        r = doc[f"{who}_realised_reward"]
        print(f"  {who}: realised reward {'n/a' if r is None else f'{r:.2f}'} (egoism "
              f"{doc[f'{who}_egoism']:.2f}), cleared the conflict at "
              f"{seconds(doc[f'{who}_time_to_clear_s'])}, {doc[f'{who}_progress_m']:.1f} m, "
              f"|a| <= {doc[f'{who}_max_abs_accel']:.1f} m/s^2, |jerk| <= "
              f"{doc[f'{who}_max_abs_jerk']:.0f} m/s^3")
    if doc.get("replaced"):
        h = doc["replaced"]
        print(f"  the human the ego replaced: egoism {h['egoism']:.2f}, cleared the conflict "
              f"at {seconds(h['time_to_clear_s'])}, {h['progress_m']:.1f} m, |a| <= "
              f"{h['max_abs_accel']:.1f} m/s^2, |jerk| <= {h['max_abs_jerk']:.1f} m/s^3")
