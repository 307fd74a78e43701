"""`prefnav bench NAME`: dispatch to a benchmark driver in prefnav.bench.<module>.

A benchmark module defines `HELP`, `add_arguments(parser)` and `run(args) -> int`, like a command module.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util

from prefnav.cli import _source_help

HELP = ("benchmarks: preference (Fig. 6 and timings), study (simulated studies: the paper's protocol vs designed pools "
        "and a stopping rule), sim (simulator steps per CPU-second), rl (throughput), page (the answering page's "
        "latency), scale (query selection on pools of 50 to 100,000 drives), state (what a state sees of the free "
        "space)")

BENCHES: dict[str, str] = {
    "preference": "prefnav.bench.preference",
    "study": "prefnav.bench.study",
    "sim": "prefnav.bench.sim",
    "rl": "prefnav.bench.rl",
    "page": "prefnav.bench.page",
    "route": "prefnav.bench.route",
    "loop": "prefnav.bench.loop",
    "scale": "prefnav.bench.scale",
    "people": "prefnav.bench.people",
    "state": "prefnav.bench.state",
}


class _BenchNamed(argparse._SubParsersAction):
    """Each benchmark's module is imported, and its arguments added, when the benchmark is the one named: building
    the parser (and `prefnav --help`, `prefnav bench --help`) imports no benchmark, nor what its drivers need."""

    def __call__(self, parser, namespace, values, option_string=None):
        p = self.choices.get(values[0]) if values else None
        if p is not None and p.get_default("_bench") is None:
            try:
                mod = importlib.import_module(BENCHES[values[0]])
            except ImportError as exc:  # a missing optional extra
                parser.error(f"benchmark {values[0]} needs a dependency that is not installed: {exc}")
            mod.add_arguments(p)
            p.set_defaults(_bench=mod)
        super().__call__(parser, namespace, values, option_string)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="bench", metavar="NAME", required=True, action=_BenchNamed)
    for name, module in BENCHES.items():
        if importlib.util.find_spec(module) is None:
            continue
        text = _source_help(module)
        sub.add_parser(name, help=text, description=text)


def run(args: argparse.Namespace) -> int:
    return int(args._bench.run(args) or 0)
