"""`prefnav invite RUN NAME...`: invite participants to a study of several people (and revoke them), printing each
one's own link."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from prefnav.errors import CliError

HELP = ("invite participants to a study (each gets a link of their own; works while `prefnav serve` runs), revoke "
        "one, or make new links for everyone")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("run", type=Path, metavar="RUN", help="a study folder (made by `prefnav learn --user web`)")
    p.add_argument("names", nargs="*", metavar="NAME", help="participants to invite (letters, digits, _ . -)")
    p.add_argument("--revoke", metavar="NAME", action="append", default=[],
                   help="revoke this participant's link (their answers stay); repeatable")
    p.add_argument("--new-tokens", action="store_true",
                   help="new links for every active participant (the old ones stop working)")


def links(run: Path, people) -> list[str]:
    """One line per participant: name and link (at the address the study was last served on)."""
    from prefnav import participants
    from prefnav.ui.address import load_port

    port = load_port(run)
    base = f"http://127.0.0.1:{port}/" if port is not None else "http://HOST:PORT/"
    return [f"  {p.name}: {participants.link(base, p)}" for p in people]


def run(args: argparse.Namespace) -> int:
    from prefnav import participants
    from prefnav.store import RunFolderError

    if not (args.names or args.revoke or args.new_tokens):
        raise CliError("name participants to invite, or give --revoke NAME or --new-tokens")
    try:
        for name in args.revoke:
            p = participants.revoke(args.run, name)
            print(f"revoked {p.name}'s link: their answers stay in {args.run}", file=sys.stderr)
        if args.new_tokens:
            people = participants.new_tokens(args.run)
            print("new links (the old ones stop working):")
            print("\n".join(links(args.run, people)))
        if args.names:
            people = participants.invite(args.run, args.names)
            print("each participant's own link (send each person theirs):")
            print("\n".join(links(args.run, people)))
    except (RunFolderError, ValueError, KeyError, OSError) as exc:
        raise CliError(str(exc).strip("'\"")) from exc
    return 0
