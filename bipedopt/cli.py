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


def _knots(text: str) -> tuple[int, int]:
    try:
        ss, ds = (int(part) for part in text.split(","))
    except ValueError as err:
        raise argparse.ArgumentTypeError(f"expected SS,DS knot counts such as 4,2; got {text!r}"
                                         ) from err
    return ss, ds


def _cmd_optimize(args: argparse.Namespace) -> int:
    """Optimize one gait at one speed on the Hydroid, print the result, optionally save it."""
    import logging

    from bipedopt.optimize.solve import optimize_gait

    if not args.quiet:
        logging.basicConfig(level=logging.INFO, format="  %(message)s")
    print(f"optimizing {args.gait} at {args.speed} m/s ...", flush=True)
    sol = optimize_gait(args.speed, args.gait, knots=args.knots, distribution=args.distribution)
    print(sol)
    print(sol.message)
    print(f"cost (8) {sol.cost:.2f} N^2.m.s | step length {sol.step_length:.4f} m | "
          f"T {sol.duration:.4f} s | T_DS {sol.ds_duration:.4f} s | limit scale "
          f"{sol.limit_scale:.4f} | {sol.stats['iterations']} iterations, "
          f"{sol.stats['solve_seconds']:.1f} s")
    if sol.report is not None:
        print(sol.report)
    if args.out:
        print(f"saved {sol.save(args.out)}")
    return 0 if sol.status in ("optimal", "infeasible") else 3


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
    opt = commands.add_parser(
        "optimize", help="optimize a periodic gait at one speed (default: heel-toe, 0.9 m/s)",
        description="Solve the paper's parametric optimization of one gait at one walking "
        "speed on the planar Hydroid, certify it, print the result. Exit code 0 for an "
        "optimal or infeasible speed (a result), 3 when the solver or certification failed.",
    )
    opt.add_argument("--speed", type=float, default=0.9, help="walking speed [m/s] (0.9)")
    opt.add_argument("--gait", default="heel-toe",
                     help="heel-toe (gait 2, default) or flat-foot (gait 1)")
    opt.add_argument("--knots", type=_knots, default=None, metavar="SS,DS",
                     help="spline knots of single and double support (default: the paper's)")
    opt.add_argument("--distribution", default="qp", choices=("qp", "paper"),
                     help="double-support force distribution in the NLP (qp)")
    opt.add_argument("--out", default=None, help="save the solution to this .npz file")
    opt.add_argument("--quiet", action="store_true", help="no progress lines")
    opt.set_defaults(func=_cmd_optimize)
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
