"""Where each evaluation episode that crashed ended: on its route (within 3 m of the modular driver's lane path:
the car was where it should be), or off it (a wrong turn or a U-turn), how many of them faced against their lane,
and how many ended within 10 m of the goal.

Reads the eval_final.json (a run folder) or evaluation.json (an evaluate folder) of each folder given:

    python scripts/where_crashes_happen.py runs/exp-town10hd-beams/runs/drlndt_aprl/seed_*
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

ON_ROUTE_M = 3.0
NEAR_GOAL_M = 10.0
COLUMNS = ("crashes", "on route", "off route", "against lane", "near goal")


def crash_places(evaluation: dict) -> dict[str, int]:
    """Counts over the crashed episodes (COLUMNS): all, on and off the route, facing against the lane, near the goal."""
    out = dict.fromkeys(COLUMNS, 0)
    for episode in evaluation["episodes"]:
        if not episode.get("collision"):
            continue
        ending = episode["ending"]
        on_route = float(ending["off_route_m"]) <= ON_ROUTE_M
        out["crashes"] += 1
        out["on route"] += on_route
        out["off route"] += not on_route
        out["against lane"] += bool(ending["wrong_way"])
        out["near goal"] += float(ending["dist_to_goal_m"]) <= NEAR_GOAL_M
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("folders", nargs="+", type=Path,
                   help="run folders (eval_final.json) or evaluate folders (evaluation.json)")
    args = p.parse_args(argv)
    total = dict.fromkeys(COLUMNS, 0)
    print(f"{'folder':<48} " + "  ".join(f"{c:>12}" for c in COLUMNS))
    for folder in args.folders:
        found = [f for f in (folder / "eval_final.json", folder / "evaluation.json") if f.is_file()]
        if not found:
            print(f"{folder}: no eval_final.json or evaluation.json", file=sys.stderr)
            return 2
        counts = crash_places(json.loads(found[0].read_text()))
        total = {c: total[c] + counts[c] for c in COLUMNS}
        print(f"{str(folder)[-48:]:<48} " + "  ".join(f"{counts[c]:>12}" for c in COLUMNS))
    print(f"{'all':<48} " + "  ".join(f"{total[c]:>12}" for c in COLUMNS))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
