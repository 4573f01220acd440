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
