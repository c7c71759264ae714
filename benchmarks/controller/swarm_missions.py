"""Write the plain waypoint missions of the swarm-size checks into ``missions/examples/``.

Vehicles in the SITL's default row (rows of 10, 5 m apart), waypoints drawn uniformly
(seeded) over a field beyond the row at the 10 m cruise altitude, default settings
otherwise: what a new user would try.

* ``waypoints_50x200.json``: 50 vehicles, 200 waypoints over 300 x 200 m;
* ``waypoints_200x600.json``: 200 vehicles, 600 waypoints over 1 km x 270 m.

Usage: ``python benchmarks/controller/swarm_missions.py``.
"""

from __future__ import annotations

import json
import random
from pathlib import Path

import missions

EXAMPLES = Path(missions.__file__).parent / "examples"


def waypoint_mission(vehicles: int, waypoints: int, field_m: tuple[float, float],
                     seed: int) -> dict[str, object]:
    """``vehicles`` in the default row, ``waypoints`` over a field of ``field_m`` (E x N)."""
    rng = random.Random(seed)
    fleet = [
        {"id": k, "capabilities": {"visit": 1.0}, "cruise_speed_mps": 5.0,
         "max_range_m": 5000.0, "position": [5.0 * ((k - 1) % 10), 5.0 * ((k - 1) // 10), 0.0]}
        for k in range(1, vehicles + 1)
    ]
    width, depth = field_m
    row_centre = 5.0 * (min(vehicles, 10) - 1) / 2.0
    start_n = 5.0 * ((vehicles - 1) // 10) + 20.0
    points = [[round(row_centre + rng.uniform(-width / 2, width / 2), 1),
               round(start_n + rng.uniform(0.0, depth), 1), 10.0] for _ in range(waypoints)]
    return {"name": f"waypoints-{vehicles}x{waypoints}", "radius_m": 2.0, "hold_s": 1.0,
            "takeoff_alt_m": 10.0, "vehicles": fleet, "waypoints": points}


def main() -> int:
    for n, w, area, seed in ((50, 200, (300.0, 200.0), 50), (200, 600, (1000.0, 270.0), 200)):
        path = EXAMPLES / f"waypoints_{n}x{w}.json"
        path.write_text(json.dumps(waypoint_mission(n, w, area, seed), indent=1) + "\n")
        print(path)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
