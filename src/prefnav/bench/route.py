"""`prefnav bench route`: CARLA routes on the real Town10HD map (offline client): how many random pairs of driving
waypoints are routable and how much longer than the straight line the routes are, with and without lane changes."""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

from prefnav import maps
from prefnav.errors import UsageError
from prefnav.fsio import atomic_write_csv, atomic_write_json
from prefnav.maps import MAPS
from prefnav.sim.carla_route import LANE_CHANGE_M, LANE_CHANGE_PENALTY_M, MIN_LANE_CHANGE_M, RoadGraph

HELP = ("CARLA routing on the packaged Town10HD map (offline carla client): routable fraction, route / straight-line "
        "ratio and planning time, with and without lane changes")

# arm -> RoadGraph keyword arguments (None: the command-line lane-change settings)
ARMS: dict[str, dict | None] = {
    "lane_changes": None,
    "no_lane_changes": {"lane_changes": False},
    "free_changes_bound": {"change_m": 2.0, "min_change_m": 2.0, "change_penalty_m": 0.0},
}
ARM_TITLES = {"lane_changes": "lane changes", "no_lane_changes": "no lane changes",
              "free_changes_bound": "bound: 2 m changes, no penalty"}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--map", choices=MAPS, default="Town10HD", help="packaged OpenDRIVE map")
    parser.add_argument("--pairs", type=int, default=200, help="random (start, goal) pairs of driving waypoints")
    parser.add_argument("--seed", type=int, default=0, help="seed of the pair draw")
    parser.add_argument("--spacing-m", type=float, default=2.0, help="Map.generate_waypoints spacing to draw from")
    parser.add_argument("--min-dist-m", type=float, default=0.0, help="only pairs at least this far apart")
    parser.add_argument("--change-m", type=float, default=LANE_CHANGE_M, help="lane-change length where there is room")
    parser.add_argument("--min-change-m", type=float, default=MIN_LANE_CHANGE_M, help="shortest lane change")
    parser.add_argument("--penalty-m", type=float, default=LANE_CHANGE_PENALTY_M, help="cost of a lane change (m)")
    parser.add_argument("--out", type=Path, default=None, help="run folder (default runs/bench-route-TIMESTAMP)")


def draw_pairs(waypoints: list, n: int, seed: int, min_dist_m: float = 0.0) -> list[tuple[int, int]]:
    """n seeded pairs of distinct waypoint indices at least min_dist_m apart (straight line)."""
    import numpy as np

    rng = np.random.default_rng(seed)
    xy = np.array([[w.transform.location.x, w.transform.location.y] for w in waypoints])
    pairs: list[tuple[int, int]] = []
    for _ in range(1000 * n):
        if len(pairs) == n:
            return pairs
        a, b = (int(v) for v in rng.integers(len(waypoints), size=2))
        if a != b and float(np.linalg.norm(xy[a] - xy[b])) >= min_dist_m:
            pairs.append((a, b))
    raise ValueError(f"could not draw {n} pairs at least {min_dist_m} m apart")


def plan_pairs(graph: Any, waypoints: list, pairs: list[tuple[int, int]]) -> list[dict]:
    """One row per pair: routable, route length, lane changes, shortest change and planning milliseconds."""
    rows = []
    for a, b in pairs:
        t = time.perf_counter()
        r = graph.plan(waypoints[a], waypoints[b])
        ms = (time.perf_counter() - t) * 1e3
        rows.append({"routable": r is not None, "length_m": None if r is None else r.length_m, "plan_ms": ms,
                     "lane_changes": None if r is None else len(r.lane_changes),
                     "shortest_change_m": None if r is None or not r.lane_changes else
                     min((c.j - c.j0) * graph.step_m for c in r.lane_changes)})
    return rows


def summarize(rows: list[dict], straight_m: list[float], build_s: float) -> dict:
    """Routable fraction, route / straight-line ratio (median, p90, over routable pairs), planning ms, changes."""
    import numpy as np

    ok = [(r, s) for r, s in zip(rows, straight_m, strict=True) if r["routable"]]
    ratio = np.array([r["length_m"] / max(s, 1e-9) for r, s in ok]) if ok else np.array([np.nan])
    ms = np.array([r["plan_ms"] for r in rows])
    return {"pairs": len(rows), "routable": len(ok), "routable_fraction": len(ok) / max(len(rows), 1),
            "ratio_median": float(np.median(ratio)), "ratio_p90": float(np.percentile(ratio, 90)),
            "plan_ms_median": float(np.median(ms)), "plan_ms_p90": float(np.percentile(ms, 90)),
            "plan_ms_max": float(ms.max()), "build_s": build_s,
            "lane_changes_mean": float(np.mean([r["lane_changes"] for r, _ in ok])) if ok else 0.0}


def run(args: argparse.Namespace) -> int:
    from rich.console import Console
    from rich.table import Table

    if args.pairs < 1 or not args.spacing_m > 0 or args.min_dist_m < 0:
        raise UsageError("--pairs must be >= 1, --spacing-m > 0 and --min-dist-m >= 0")
    try:
        t = time.perf_counter()
        carla_map = maps.carla_map(args.map)
        map_s = time.perf_counter() - t
    except (ImportError, maps.MapChecksumError) as exc:
        raise UsageError(str(exc)) from exc
    lc = {"change_m": args.change_m, "min_change_m": args.min_change_m, "change_penalty_m": args.penalty_m}
    graphs, build_s = {}, {}
    try:
        for arm, kw in ARMS.items():
            t = time.perf_counter()
            graphs[arm] = RoadGraph(carla_map, **(lc if kw is None else kw))
            build_s[arm] = time.perf_counter() - t
        waypoints = carla_map.generate_waypoints(args.spacing_m)
        pairs = draw_pairs(waypoints, args.pairs, args.seed, args.min_dist_m)
    except ValueError as exc:
        raise UsageError(str(exc)) from exc
    out = args.out or Path("runs") / time.strftime("bench-route-%Y%m%d-%H%M%S")
    if out.exists() and any(out.iterdir()):
        raise UsageError(f"{out} is not empty: choose a new --out")
    out.mkdir(parents=True, exist_ok=True)
    config = {"bench": "route", "map": args.map, "pairs": args.pairs, "seed": args.seed, "spacing_m": args.spacing_m,
              "min_dist_m": args.min_dist_m, "lane_change": lc, "step_m": graphs["lane_changes"].step_m,
              "arms": {a: (lc if kw is None else kw) for a, kw in ARMS.items()}}
    atomic_write_json(out / "config.json", config)
    straight = [waypoints[a].transform.location.distance(waypoints[b].transform.location) for a, b in pairs]
    rows = {arm: plan_pairs(g, waypoints, pairs) for arm, g in graphs.items()}
    summary: dict[str, Any] = {arm: summarize(rows[arm], straight, build_s[arm]) for arm in ARMS}
    with_lc, without = rows["lane_changes"], rows["no_lane_changes"]
    both = [(w["length_m"], o["length_m"]) for w, o in zip(with_lc, without, strict=True)
            if w["routable"] and o["routable"]]
    summary["comparison"] = {
        "ratio_median_without_over_with": summary["no_lane_changes"]["ratio_median"]
        / summary["lane_changes"]["ratio_median"],
        "ratio_p90_without_over_with": summary["no_lane_changes"]["ratio_p90"] / summary["lane_changes"]["ratio_p90"],
        "paired_length_without_over_with_median": _quantile([o / w for w, o in both], 50),
        "paired_length_without_over_with_p90": _quantile([o / w for w, o in both], 90),
        "routable_only_with_lane_changes": sum(w["routable"] and not o["routable"]
                                               for w, o in zip(with_lc, without, strict=True)),
    }
    summary["map_build_s"] = map_s
    summary["lanes"] = len(graphs["lane_changes"].keys)
    summary["lane_change_edges"] = len(graphs["lane_changes"].changes)
    atomic_write_csv(out / "routes.csv", [
        {"pair": k, "start": str(_key(waypoints[a])), "goal": str(_key(waypoints[b])), "straight_m": straight[k],
         **{f"{arm}_{f}": rows[arm][k][f] for arm in ARMS for f in ("routable", "length_m", "lane_changes",
                                                                     "shortest_change_m", "plan_ms")}}
        for k, (a, b) in enumerate(pairs)])
    atomic_write_json(out / "summary.json", summary)
    console = Console(width=max(140, Console().width))
    table = Table(title=f"{args.map} routes between {args.pairs} random pairs of driving waypoints (seed {args.seed}; "
                        f"map built offline in {map_s:.2f} s, {summary['lanes']} lanes)")
    for col in ("routing", "routable", "ratio median", "ratio p90", "plan ms median", "plan ms p90", "build s",
                "changes/route"):
        table.add_column(col, justify="left" if col == "routing" else "right", no_wrap=True)
    for arm in ARMS:
        s = summary[arm]
        table.add_row(ARM_TITLES[arm], f"{s['routable']}/{s['pairs']} ({s['routable_fraction']:.1%})",
                      f"{s['ratio_median']:.2f}", f"{s['ratio_p90']:.2f}", f"{s['plan_ms_median']:.2f}",
                      f"{s['plan_ms_p90']:.2f}", f"{s['build_s']:.2f}", f"{s['lane_changes_mean']:.2f}")
    console.print(table)
    c = summary["comparison"]
    console.print(f"route / straight-line ratio, without over with lane changes: median "
                  f"{c['ratio_median_without_over_with']:.2f}x, p90 {c['ratio_p90_without_over_with']:.2f}x; pairs "
                  f"routable both ways: the route without is {_fmt(c['paired_length_without_over_with_median'])}x "
                  f"(median), {_fmt(c['paired_length_without_over_with_p90'])}x (p90) as long; "
                  f"{c['routable_only_with_lane_changes']} pairs are routable only with lane changes")
    console.print(f"lane changes of {args.change_m:g} m (down to {args.min_change_m:g} m on short roads), "
                  f"penalty {args.penalty_m:g} m; wrote {out}/config.json, summary.json, routes.csv")
    return 0


def _quantile(values: list[float], q: float) -> float | None:
    import numpy as np

    return float(np.percentile(values, q)) if values else None


def _fmt(x: float | None) -> str:
    return "-" if x is None else f"{x:.2f}"


def _key(wp: Any) -> tuple[int, int, int]:
    return int(wp.road_id), int(wp.section_id), int(wp.lane_id)
