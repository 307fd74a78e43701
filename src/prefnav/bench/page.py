"""`prefnav bench page`: the answering page's answer → next pair latency in headless Chromium, strict and weak
studies side by side on the same designed query set, median over the answers (and the server's share)."""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path
from typing import Any

from prefnav import generation
from prefnav.errors import UsageError
from prefnav.fsio import atomic_write_csv, atomic_write_json
from prefnav.session import PreferenceSession, SessionConfig
from prefnav.ui.app import start_server

HELP = ("the answering page: answer → next pair drawn (ms, headless Chromium), strict and --weak studies on one "
        "query set, median over the answers")

PRESETS = {"smoke": {"n": 12, "answers": 4, "max_steps": 200}, "full": {"n": 50, "answers": 24, "max_steps": 1000}}
CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--no-first-run", "--disable-background-networking",
                 "--disable-component-update"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--preset", choices=sorted(PRESETS), default="full", help="set size and answers")
    parser.add_argument("--answers", type=int, default=None, help="answers per arm (default: the preset's)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the query set and the studies")
    parser.add_argument("--out", type=Path, default=None, help="run folder (default runs/bench-page-TIMESTAMP)")
    parser.add_argument("--chromium", default=CHROMIUM, help="the Chromium binary")


def _answers(n: int, weak: bool) -> list[str]:
    """The keys pressed: A, B and (weak) about the same, in a fixed pattern."""
    cycle = ["a", "b", "s", "a", "b"] if weak else ["a", "b", "a"]
    return [cycle[k % len(cycle)] for k in range(n)]


def run_arm(browser: Any, run_dir: Path, trajset: Any, *, weak: bool, answers: int, seed: int) -> dict[str, Any]:
    """One study served in-process and answered by keys in a fresh page; the page's own round-trip timings."""

    cfg = SessionConfig(n_queries=answers + 1, weak=weak, seed=seed, person_model="fixed")
    session = PreferenceSession.create(run_dir, trajset, cfg)
    atomic_write_json(run_dir / "page.json", {"instructions_seen": True})
    server = start_server(session, "127.0.0.1", 0, run_dir=run_dir)
    try:
        server.app.state.study.media.wait_warm(600)  # as after the first clips: every drive's media rendered
        page = browser.new_page(viewport={"width": 1280, "height": 800})
        page.goto(server.url)
        page.wait_for_function("window.prefnav.ready && window.prefnav.shownQuery !== null", timeout=120_000)
        page.wait_for_timeout(1000)  # the page prefetches the set's media
        server_ms = []
        for k, key in enumerate(_answers(answers, weak)):
            page.keyboard.press(key)
            page.wait_for_function(f"document.body.dataset.answered === '{k + 1}' && !window.prefnav.busy",
                                   timeout=120_000)
            server_ms.append(session.last_update_cpu_s * 1000)
        timings = page.evaluate("window.prefnav.timings")
        split = page.evaluate("window.prefnav.breakdown")
        busy_shown = page.evaluate("window.prefnav.busyShown || 0")
        page.close()
    finally:
        server.stop()
        session.close()
    return {
        "weak": weak,
        "n": len(timings),
        "median_ms": statistics.median(timings),
        "p90_ms": sorted(timings)[int(0.9 * (len(timings) - 1))],
        "max_ms": max(timings),
        "median_request_ms": statistics.median(b["server_ms"] for b in split),
        "median_display_ms": statistics.median(b["display_ms"] for b in split),
        "median_update_cpu_ms": statistics.median(server_ms),
        "busy_indicator_shown": int(busy_shown),
        "timings_ms": [round(t, 1) for t in timings],
    }


def run(args: argparse.Namespace) -> int:
    from rich.console import Console
    from rich.table import Table

    preset = dict(PRESETS[args.preset])
    answers = args.answers if args.answers is not None else preset["answers"]
    if answers < 1:
        raise UsageError("--answers must be >= 1")
    if not Path(args.chromium).exists():
        raise UsageError(f"no Chromium at {args.chromium} (apt-get install chromium)")
    try:
        from playwright.sync_api import sync_playwright
    except ImportError as exc:
        raise UsageError(f"`prefnav bench page` needs playwright (pip install playwright): {exc}") from exc

    out = args.out or Path("runs") / time.strftime("bench-page-%Y%m%d-%H%M%S")
    if out.exists() and any(out.iterdir()):
        raise UsageError(f"{out} is not empty: choose a new --out")
    out.mkdir(parents=True, exist_ok=True)
    config = {"bench": "page", "preset": args.preset, "answers": answers, "seed": args.seed, **preset}
    atomic_write_json(out / "config.json", config)
    console = Console()
    t = time.perf_counter()
    trajset = generation.generate_set(generation.GenerationConfig(
        n=preset["n"], town={"max_steps": preset["max_steps"]}), seed=args.seed)
    console.print(f"query set: {trajset.n} designed drives in {time.perf_counter() - t:.1f} s")
    rows = []
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=args.chromium, headless=True, args=CHROMIUM_ARGS)
        try:
            for weak in (False, True):
                name = "weak" if weak else "strict"
                rows.append({"arm": name, **run_arm(browser, out / name, trajset, weak=weak, answers=answers,
                                                     seed=args.seed)})
        finally:
            browser.close()
    atomic_write_csv(out / "timings.csv", [{"arm": r["arm"], "answer": k + 1, "roundtrip_ms": v}
                                          for r in rows for k, v in enumerate(r["timings_ms"])])
    summary = {r["arm"]: {k: v for k, v in r.items() if k != "timings_ms"} for r in rows}
    summary["weak_over_strict_median"] = summary["weak"]["median_ms"] / summary["strict"]["median_ms"]
    atomic_write_json(out / "summary.json", summary)
    table = Table(title=f"answer → next pair drawn, headless Chromium, {answers} answers per arm ({out})")
    for col in ("arm", "median ms", "p90 ms", "max ms", "request ms", "display ms", "update CPU ms", "busy shown"):
        table.add_column(col, justify="right")
    for r in rows:
        table.add_row(r["arm"], f"{r['median_ms']:.0f}", f"{r['p90_ms']:.0f}", f"{r['max_ms']:.0f}",
                      f"{r['median_request_ms']:.0f}", f"{r['median_display_ms']:.0f}",
                      f"{r['median_update_cpu_ms']:.0f}", str(r["busy_indicator_shown"]))
    console.print(table)
    console.print(f"weak / strict median: {summary['weak_over_strict_median']:.2f}")
    print(json.dumps({k: round(v["median_ms"], 1) for k, v in summary.items() if isinstance(v, dict)}))
    return 0
