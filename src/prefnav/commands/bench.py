"""`prefnav bench NAME`: dispatch to a benchmark driver in prefnav.bench.<module>.

A benchmark module defines `HELP`, `add_arguments(parser)` and `run(args) -> int`, like a command module.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util

HELP = ("benchmarks: preference (Fig. 6 and timings), study (simulated studies: the paper's protocol vs designed pools "
        "and a stopping rule), sim (simulator steps per CPU-second), rl (throughput), page (the answering page's "
        "latency)")

BENCHES: dict[str, str] = {
    "preference": "prefnav.bench.preference",
    "study": "prefnav.bench.study",
    "sim": "prefnav.bench.sim",
    "rl": "prefnav.bench.rl",
    "page": "prefnav.bench.page",
    "route": "prefnav.bench.route",
    "loop": "prefnav.bench.loop",
}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="bench", metavar="NAME", required=True)
    for name, module in BENCHES.items():
        if importlib.util.find_spec(module) is None:
            continue
        mod = importlib.import_module(module)
        p = sub.add_parser(name, help=mod.HELP, description=mod.HELP)
        mod.add_arguments(p)
        p.set_defaults(_bench=mod)


def run(args: argparse.Namespace) -> int:
    return int(args._bench.run(args) or 0)
