"""Command-line interface: ``bipedopt <command>`` (also ``python -m bipedopt``).

Each command is a function ``_cmd_<name>(args) -> int`` registered in
:func:`build_parser`. Errors that a user can cause (:class:`BipedOptError`) are
printed as one line on stderr with exit code 1; usage errors exit with code 2.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from bipedopt import __version__
from bipedopt.exceptions import BipedOptError


def _cmd_info(args: argparse.Namespace) -> int:
    """Print the summary of the planar Hydroid (Table I / Table IV)."""
    from bipedopt.robot.biped import Biped

    print(Biped.hydroid().info())
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with one subparser per command."""
    parser = argparse.ArgumentParser(
        prog="bipedopt",
        description="Optimal periodic walking gaits of planar bipeds with feet "
        "(Hobon et al., Robotica 2021).",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    commands = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    info = commands.add_parser(
        "info", help="summarize the Hydroid robot model: masses, lengths, actuator limits",
        description="Print the planar Hydroid's masses, segment lengths, foot geometry, "
        "and Table IV actuator limits.",
    )
    info.set_defaults(func=_cmd_info)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line ``argv`` (default: ``sys.argv[1:]``) and return the exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except BipedOptError as err:
        print(f"{parser.prog}: error: {err}", file=sys.stderr)
        return 1
