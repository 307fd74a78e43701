"""The `prefnav` command: a thin dispatcher; each subcommand lives in prefnav.commands.<name>.

A subcommand module defines `HELP` (its one line in `prefnav --help`), `add_arguments(parser)` and
`run(args) -> int`. Command modules import only argparse-level things at the top and their heavy dependencies
inside `run`, so that building the parser stays fast and `prefnav learn` never imports torch or the web stack.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import sys
from collections.abc import Sequence

from prefnav import __version__
from prefnav.errors import CliError, disk_full, disk_full_message

# name -> module; each module's HELP is its one line. The order is the order in `prefnav --help`.
COMMANDS: dict[str, str] = {
    "demo": "prefnav.commands.demo",
    "generate": "prefnav.commands.generate",
    "learn": "prefnav.commands.learn",
    "serve": "prefnav.commands.serve",
    "vae": "prefnav.commands.vae",
    "train": "prefnav.commands.train",
    "evaluate": "prefnav.commands.evaluate",
    "select": "prefnav.commands.select",
    "experiment": "prefnav.commands.experiment",
    "loop": "prefnav.commands.loop",
    "check": "prefnav.commands.check",
    "export": "prefnav.commands.export",
    "invite": "prefnav.commands.invite",
    "status": "prefnav.commands.status",
    "bench": "prefnav.commands.bench",
}


class RegistryChoices(Sequence[str]):
    """argparse `choices` read from a registry (its names) when argparse first needs them: checking a value given
    for the option, or printing the command's help. Building the parser stays fast: the registries live beside
    JAX, which every `prefnav` command would otherwise import at startup."""

    def __init__(self, module: str, name: str):
        self.module, self.name = module, name
        self._names: tuple[str, ...] | None = None

    def _resolve(self) -> tuple[str, ...]:
        if self._names is None:
            self._names = tuple(getattr(importlib.import_module(self.module), self.name))
        return self._names

    def __getitem__(self, i):  # type: ignore[override]
        return self._resolve()[i]

    def __len__(self) -> int:
        return len(self._resolve())

    def __contains__(self, value: object) -> bool:
        return value in self._resolve()


class _Unavailable:
    def __init__(self, name: str, exc: ImportError):
        self.name, self.exc = name, exc

    def run(self, args: argparse.Namespace) -> int:
        raise CliError(f"`prefnav {self.name}` needs a dependency that is not installed: {self.exc}. "
                       "Install the extras: pip install -e '.[dev]' (or ./scripts/bootstrap)")


def _simulator_error(exc: Exception) -> bool:
    """A CARLA server that failed or went away, or a missing `carla` client: a user-facing error, not a bug."""
    carla = sys.modules.get("prefnav.sim.carla_session")
    if carla is None:
        return False
    return isinstance(exc, carla.CarlaError) or (isinstance(exc, ImportError) and carla.INSTALL_HINT in str(exc))


def _available(module: str) -> bool:
    return importlib.util.find_spec(module) is not None


def _source_help(module: str) -> str:
    """A module's HELP read from its source, for a command whose import failed ("" when it has none)."""
    import ast

    try:
        tree = ast.parse(open(importlib.util.find_spec(module).origin, encoding="utf-8").read())
    except (AttributeError, TypeError, OSError, SyntaxError):
        return ""
    for node in tree.body:
        if isinstance(node, ast.Assign) and [getattr(t, "id", None) for t in node.targets] == ["HELP"]:
            try:
                return str(ast.literal_eval(node.value))
            except ValueError:
                return ""
    return ""


class HelpWithDefaults(argparse.HelpFormatter):
    """Each option's help ends with its default, unless it names its default itself (or has none worth saying)."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        if (not action.option_strings or "default" in text.lower() or action.default in (None, False, argparse.SUPPRESS)
                or isinstance(action, argparse._HelpAction | argparse._VersionAction)):
            return text
        return f"{text} (default: %(default)s)" if text else "default: %(default)s"


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="prefnav", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"prefnav {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, module in COMMANDS.items():
        if not _available(module):
            continue
        try:
            mod = importlib.import_module(module)
        except ImportError as exc:  # a missing optional extra: say so when the command is run
            p = sub.add_parser(name, help=f"{_source_help(module)} (unavailable: {exc})".lstrip())
            p.set_defaults(_module=_Unavailable(name, exc))
            continue
        p = sub.add_parser(name, help=mod.HELP, description=mod.HELP, formatter_class=HelpWithDefaults)
        mod.add_arguments(p)
        p.set_defaults(_module=mod)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "command", None):
        parser.print_help()
        return 2
    try:
        return int(args._module.run(args) or 0)
    except CliError as exc:
        print(f"prefnav {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except Exception as exc:
        full = disk_full(exc)  # a full disk anywhere (a log, a checkpoint, a set, weights.json): one line, exit 2
        if full is not None:
            print(f"prefnav {args.command}: error: {disk_full_message(full)}", file=sys.stderr)
            return 2
        if not _simulator_error(exc):
            raise
        print(f"prefnav {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"prefnav {args.command}: interrupted; the run folder keeps what was done", file=sys.stderr)
        return 130


if __name__ == "__main__":  # `python -m prefnav.cli`: run the imported module, whose CliError the commands raise
    from prefnav.cli import main as _main

    sys.exit(_main())
