"""Every option says what it does and its default; `prefnav --version`."""

import argparse

import pytest

from prefnav import __version__, cli


def _subparsers():
    p = cli.build_parser()
    return next(a for a in p._actions if isinstance(a, argparse._SubParsersAction)).choices


@pytest.mark.parametrize("name", sorted(_subparsers()))
def test_every_option_has_help_and_its_default(name):
    sp = _subparsers()[name]
    for a in sp._actions:
        if not a.option_strings or isinstance(a, argparse._HelpAction):
            continue
        assert a.help, f"prefnav {name} {a.option_strings[0]} has no help text"
        if a.default not in (None, False, argparse.SUPPRESS):
            helped = sp._get_formatter()._get_help_string(a) % {"default": a.default, "choices": a.choices,
                                                                 "metavar": a.metavar, "dest": a.dest}
            assert "default" in helped.lower(), f"prefnav {name} {a.option_strings[0]} does not say its default"


def test_version(capsys):
    with pytest.raises(SystemExit) as e:
        cli.main(["--version"])
    assert e.value.code == 0 and capsys.readouterr().out.strip() == f"prefnav {__version__}"


def test_building_the_parser_imports_no_jax():
    import subprocess
    import sys

    code = "import sys; from prefnav import cli; cli.build_parser(); assert 'jax' not in sys.modules, 'jax'"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr


def test_each_command_has_one_help_its_modules_in_the_order_of_commands():
    import importlib

    assert list(_subparsers()) == list(cli.COMMANDS) == ["demo", "generate", "learn", "serve", "vae", "train",
                                                          "evaluate", "select", "experiment", "loop", "check", "export",
                                                          "invite", "status", "bench"]
    for name, module in cli.COMMANDS.items():
        # a command whose import fails (a missing extra) is still listed with its HELP, read from its source
        assert cli._source_help(module) == importlib.import_module(module).HELP, name
