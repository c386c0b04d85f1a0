"""Command-line interface: ``bipedopt <command>`` (also ``python -m bipedopt``).

Commands: ``optimize`` (solve one gait at one speed; optionally write the
solution, an HTML animation and the figures), ``info [sol.npz]`` (the robot, or
a saved solution), ``verify sol.npz`` (re-certify), ``plot sol.npz`` (the
paper's figures), ``play sol.npz`` (meshcat on localhost, or ``--html``),
``simulate sol.npz`` (forward simulation under the QP controller or open loop; its
page or meshcat playback beside the plan's ghost),
``scales`` (each joint's limit scale alone at a speed), ``size`` (actuators sized for
every speed up to a target), ``sweep`` (speed sweeps, Fig. 8), ``compile`` (the NLP
kernels, once per machine).

Each command is a function ``_cmd_<name>(args) -> int`` registered in
:func:`build_parser`. Errors that a user can cause (:class:`BipedOptError`) are
printed as one line on stderr with exit code 1; usage errors exit with code 2;
a solver or certification failure exits with code 3. An interrupt (Ctrl-C, or SIGTERM,
which a command takes as Ctrl-C) ends with one line and exit code 128 + the signal's
number (130, 143); a sweep keeps every finished point in its ``--out`` file.
"""

from __future__ import annotations

import argparse
import functools
import math
import os
import signal
import sys
import threading
import time
import warnings
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path

from bipedopt import __version__
from bipedopt.exceptions import BipedOptError, ParameterError
from bipedopt.optimize.sweep.continuation import CHAIN_LENGTH, SEED_STARTS


def _cmd_info(args: argparse.Namespace) -> int:
    """Print the summary of the planar Hydroid (Table I / Table IV), or of a saved solution."""
    if args.solution is None:
        from bipedopt.robot.biped import Biped

        print(Biped.hydroid().info())
        return 0
    print(_solution_summary(_load(args.solution)))
    return 0


def _load(path: str):
    """Load a saved solution; any unreadable file becomes a one-line :class:`ParameterError`."""
    from bipedopt.optimize.evaluate import with_motion
    from bipedopt.solution import load_solution

    try:
        return with_motion(load_solution(path))  # (format /1 files: the motion from x)
    except BipedOptError as err:
        if "\n" not in str(err).strip():
            raise
        raise BipedOptError(f"cannot read {path}: {_first_line(err)}") from err
    except (OSError, ValueError, KeyError, TypeError) as err:
        raise ParameterError("solution file", path, "a readable .npz file saved by "
                             "GaitSolution.save or `bipedopt optimize --out`",
                             f"({type(err).__name__}: {_first_line(err)})") from err


def _first_line(err: BaseException) -> str:
    lines = str(err).strip().splitlines()
    return lines[0] if lines else type(err).__name__


def _solution_summary(sol) -> str:
    """Multi-line summary of a solution: result, limits used, margins, impacts."""
    import numpy as np

    robot = sol.robot
    lines = [repr(sol), sol.message,
             f"cost (8) {sol.cost:.2f} N^2.m.s | step length {sol.step_length:.4f} m | "
             f"T {sol.duration:.4f} s | T_DS {sol.ds_duration:.4f} s | limit scale "
             f"{sol.limit_scale:.4f}",
             f"knots {sol.knots} | distribution {sol.distribution} | "
             f"{sol.stats.get('iterations', '?')} iterations | robot {robot.name} | "
             f"{len(sol.t)} samples"]
    lines.append("peak |torque| per joint [N.m] / Table IV limit:")
    for k, name in enumerate(robot.actuated_joint_names):
        lines.append(f"  {name:<12} {np.abs(sol.tau[:, k]).max():8.2f} / "
                     f"{robot.torque_limit[k]:.1f}")
    if sol.margins:
        lines += _margin_lines(sol.margins)
    if sol.violated:
        lines.append("violated under the printed limits: " + ", ".join(sol.violated))
    for imp in sol.impulses:
        lines.append(f"impact {imp['label']} at t = {imp['time']:.4f} s: "
                     + "; ".join(f"{s} {np.round(np.asarray(imp[s]), 4).tolist()}"
                                 for s in ("left", "right")) + " (ix, iz [N.s], m_y [N.m.s])")
    return "\n".join(lines)


def _margin_lines(margins: dict) -> list[str]:
    """The NLP's smallest margin per family, with the convention in the header.

    As in ``verify``: a margin >= 0 is satisfied, and one within the tolerance counts as
    satisfied (``ok``) -- here IPOPT's constraint tolerance on the NLP's rows, which are
    normalised (by the limits, the weight), the tolerance the solve was accepted at.
    """
    from bipedopt.constraints import NAMES, family, ordered
    from bipedopt.optimize.ipopt import DEFAULT_IPOPT

    tol = DEFAULT_IPOPT["ipopt.constr_viol_tol"]
    lines = [f"smallest margin of the NLP's rows per constraint family (>= 0 satisfied; ok "
             f"when >= -{tol:.0e}, IPOPT's tolerance on the normalised rows; equalities: "
             "minus the largest residual):"]
    for name in ordered(margins):
        margin, where = margins[name]
        eq = family(name).equation if name in NAMES else "transcription tie"
        lines.append(f"  {'ok  ' if margin >= -tol else 'FAIL'} {name:<12} {margin:+.3e}  "
                     f"at {where}  [{eq}]")
    return lines


def _check_speed_and_gait(args: argparse.Namespace) -> None:
    """Check ``--speed`` and ``--gait`` of a one-speed command before it announces its solve.

    A bad one: its error alone, nothing on stdout.
    """
    from bipedopt.gait.catalog import get_gait
    from bipedopt.optimize.solve import check_speed

    check_speed(args.speed, "--speed")
    get_gait(args.gait)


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

    from bipedopt.optimize.strategy import optimize_gait

    _check_speed_and_gait(args)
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
    if args.html:
        from bipedopt.viz import to_html

        print(f"wrote {to_html(sol, args.html, steps=args.steps)}")
    if args.figures:
        _write_figures(sol, args.figures, ("png",))
    return 0 if sol.status in ("optimal", "infeasible") else 3


def _cmd_scales(args: argparse.Namespace) -> int:
    """The smallest scale of each joint's (or family's) limits alone at one speed."""
    import logging

    from bipedopt.optimize.sizing import check_out_path, limit_scales

    if not args.quiet:
        logging.basicConfig(level=logging.INFO, format="  %(message)s")
    check_out_path(args.out)
    _check_speed_and_gait(args)
    print(f"limit scales of {args.gait} at {args.speed} m/s by {args.by} ...", flush=True)
    res = limit_scales(args.speed, args.gait, by=args.by, knots=args.knots)
    print(res.table())
    if args.out:
        print(f"wrote {res.save(args.out)}")
    known = all(math.isfinite(g.scale) or g.scale == math.inf for g in res.groups.values())
    return 0 if known else 3


def _cmd_size(args: argparse.Namespace) -> int:
    """Size the actuators so that every speed up to ``--speed`` is feasible."""
    import logging

    from bipedopt.optimize.sizing import cell_weights, check_out_path, size_actuators

    if not args.quiet:
        logging.basicConfig(level=logging.INFO, format="  %(message)s")
    check_out_path(args.out)
    _check_speed_and_gait(args)
    weights = dict(args.weight) or None
    cell_weights(weights)  # (an unknown limit group: its error before the announcement)
    print(f"sizing the actuators of {args.gait} up to {args.speed} m/s ...", flush=True)
    res = size_actuators(args.gait, args.speed, knots=args.knots, weights=weights,
                         certify=not args.no_certify)
    print(res.table())
    if args.out:
        print(f"wrote {res.save(args.out)}")
    return 0 if res.status in ("certified", "sized", "infeasible") else 3


def _weight(text: str) -> tuple[str, float]:
    """``NAME=W``: a limit cell, family or joint kind and its weight."""
    name, sep, value = text.partition("=")
    try:
        weight = float(value)
    except ValueError:
        weight = math.nan
    if not sep or not name or not (math.isfinite(weight) and weight > 0):
        raise argparse.ArgumentTypeError(f"expected NAME=WEIGHT with a weight > 0, such as "
                                         f"torque=1 or velocity.hip=0.5; got {text!r}")
    return name, weight


def _write_figures(sol, directory: str, formats) -> None:
    from bipedopt.viz import save_figures

    for path in save_figures(sol, directory, formats):
        print(f"wrote {path}")


def _cmd_verify(args: argparse.Namespace) -> int:
    """Re-certify a saved solution on a dense grid (exit code 3 when a check fails)."""
    from bipedopt.verify import verify

    sol = _load(args.solution)
    print(repr(sol), flush=True)
    try:
        report = verify(sol, n=args.samples)
    except RuntimeError as err:  # CasADi: the decision vector does not fit the NLP
        raise BipedOptError(
            f"cannot verify {args.solution}: its decision vector does not fit the problem "
            f"this bipedopt version builds ({_first_line(err)[:120]}); re-solve it with "
            "`bipedopt optimize`") from err
    print(report)
    return 0 if report.passed else 3


def _cmd_plot(args: argparse.Namespace) -> int:
    """Write the paper's figures of a saved solution."""
    sol = _load(args.solution)
    _write_figures(sol, args.figures, args.format)
    return 0


def _cmd_sweep(args: argparse.Namespace) -> int:
    """Sweep speeds for one or more gaits; write the CSV, the table and the Fig. 8 plot."""
    from bipedopt.gait.catalog import get_gait
    from bipedopt.optimize.sweep import plot_sweeps, sweep_gaits

    speeds = _speeds(args)
    for gait in args.gait:  # (an unknown one: its error alone, before the announcement)
        get_gait(gait)
    _announce_sweep(args, speeds)
    kw = {"knots": args.knots, "resolution": args.resolution, "out": args.out,
          "progress": not args.quiet, "relax": args.relax,
          "chain_length": args.chain_length, "seed_starts": args.seed_starts}
    results = sweep_gaits(args.gait, speeds, jobs=args.jobs, **kw)
    for res in results:
        ranges = [(round(a, 4), round(b, 4)) for a, b in res.feasible_intervals()]
        print(f"{res.gait}: feasible {ranges}{_relaxation_note(res)}")
        for end in res.binding_at_ends():
            print(_end_line(end))
        if res.missing:
            print(f"  missing (interrupted): {res.missing}")
    if any(res.interrupted for res in results):
        return _interrupted_code()  # (the sweep said how to resume; no figure)
    if args.plot:
        plot_sweeps(results, path=args.plot)
        print(f"figure {args.plot}")
    return 0


def _end_line(end: dict) -> str:
    """One end of a feasible interval: what stops it, or that the swept speeds end there.

    An end with no infeasible speed beyond it is the first or last speed swept, optimal:
    no range end of the gait, only of the list (its own binding families are given).
    """
    families = ", ".join(end["families"]) or "-"
    head = f"  {end['end']} end {end['speed']:.4f} m/s: "
    if end["beyond"] is not None:
        line = head + f"{end['beyond']:.4f} m/s is infeasible ({families})"
    else:
        which = "first" if end["end"] == "low" else "last"
        line = head + f"the {which} speed swept, optimal (binding there: {families})"
    if end["failed"]:
        line += f"; failed between: {', '.join(f'{v:.4f}' for v in end['failed'])} m/s"
    return line


def _announce_sweep(args: argparse.Namespace, speeds) -> None:
    """Say on stderr what the sweep will solve, and where its points go (or that they don't).

    A sweep runs for minutes to hours, and without ``--out`` an interrupted one starts
    over: that is said even with ``--quiet``.
    """
    if not args.quiet:
        bisect = (f", range ends bisected to {args.resolution} m/s" if args.resolution
                  else "")
        print(f"sweeping {', '.join(args.gait)} at {len(speeds)} speeds from {speeds[0]:g} "
              f"to {speeds[-1]:g} m/s (step {args.step:g}){bisect}, {args.jobs} job"
              f"{'' if args.jobs == 1 else 's'}", file=sys.stderr)
    if args.out is None:
        print("bipedopt: warning: no --out: the points are not saved, and an interrupted "
              "sweep starts over (give --out FILE.csv to keep them and resume)",
              file=sys.stderr)
    elif not args.quiet:
        print(f"points appended to {args.out} (re-run the same command to resume)",
              file=sys.stderr)


def _relaxation_note(res) -> str:
    """``" (relaxed in N rounds)"`` for a relaxed sweep result, else nothing."""
    if res.relaxation_rounds is None:
        return ""
    n = res.relaxation_rounds
    stop = "" if res.relaxed_to_fixed_point is not False else ", stopped before a fixed point"
    return f" (relaxed in {n} round{'' if n == 1 else 's'}{stop})"


def _cmd_compile(args: argparse.Namespace) -> int:
    """Compile the NLP kernels of the built-in robot's gaits into the cache, and wait."""
    from bipedopt.gait.catalog import get_gait
    from bipedopt.optimize import compiled
    from bipedopt.optimize.kernels import precompile
    from bipedopt.optimize.problem import ProblemOptions, build_problem

    if not compiled.enabled():
        raise BipedOptError("compiling is turned off (BIPEDOPT_COMPILE=0): unset it to "
                            "compile the kernels")
    if compiled.compiler() is None:
        raise BipedOptError("no C compiler found (CC, default cc): install one (e.g. "
                            "`apt-get install gcc`) or set CC")
    gaits = [get_gait(g) for g in args.gait]  # (unknown names: a clear error first)
    t = time.perf_counter()
    problems = [build_problem(g, knots=args.knots, options=ProblemOptions(lift_dynamics=lift))
                for g in gaits for lift in (False, True)]
    counts = precompile(problems)
    print(f"{counts['compiled']} of {counts['kernels']} kernels compiled "
          f"({time.perf_counter() - t:.0f} s) in {compiled.cache_dir()}")
    if counts["missing"]:
        print(f"{counts['missing']} left to CasADi's virtual machine (compilation failed: "
              "see the .failed files there)")
    return 0


def _cmd_play(args: argparse.Namespace) -> int:
    """Play a saved solution in meshcat on localhost, or write it as an HTML page."""
    sol = _load(args.solution)
    if args.html:
        from bipedopt.viz import to_html

        print(f"wrote {to_html(sol, args.html, steps=args.steps, rate=args.rate)}")
        return 0
    from bipedopt.viz import play

    return _serve(functools.partial(play, sol, steps=args.steps, rate=args.rate,
                                    forces=not args.no_forces, open=args.open,
                                    host=args.host, port=args.port), args.once)


def _serve(start, once: bool) -> int:
    """Play in meshcat with ``start()`` (it returns the player), then serve until Ctrl-C.

    Ctrl-C, SIGTERM or SIGHUP, while it plays or serves, stops the server it started.
    Returns 128 + the number of a SIGTERM or SIGHUP that stopped it, else 0 (Ctrl-C is how
    a user ends the serving).

    Args:
        start: starts the server, plays, returns the player.
        once: stop the server once it has played.
    """
    stopped = _StopSignals()
    try:
        player = start()
        try:
            if not once:
                print("serving the animation (replay it from the viewer's Animations panel); "
                      "press Ctrl-C to stop", flush=True)
                while player.running:
                    time.sleep(0.5)
        finally:
            player.close()
    except KeyboardInterrupt:
        pass
    finally:
        stopped.restore()
    return 128 + stopped.signal if stopped.signal else 0


class _StopSignals:
    """SIGTERM and SIGHUP stop ``play`` as Ctrl-C does: by a KeyboardInterrupt.

    Their default action ends Python at once, with no ``finally`` run: the meshcat server
    it started would be left serving on its port. ``signal`` is the one received (0:
    none, or SIGINT), for the exit code 128 + signal of a process stopped by it.
    """

    def __init__(self):
        import signal

        self.signal = 0
        self.saved = {}
        for sig in (signal.SIGTERM, getattr(signal, "SIGHUP", None)):
            if sig is not None:
                self.saved[sig] = signal.signal(sig, self.stop)

    def stop(self, signum, frame) -> None:
        """The handler: note the signal and interrupt what runs."""
        self.signal = signum
        raise KeyboardInterrupt

    def restore(self) -> None:
        """Put the handlers back as they were."""
        import signal

        for sig, handler in self.saved.items():
            signal.signal(sig, handler)


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError as err:
        raise argparse.ArgumentTypeError(f"expected a positive integer; got {text!r}") from err
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer; got {text!r}")
    return value


def _grid_samples(text: str) -> int:
    """A dense grid's samples per step: at least :data:`bipedopt.verify.MIN_GRID`."""
    from bipedopt.verify import MIN_GRID

    try:
        value = int(text)
    except ValueError:
        value = None
    if value is None or value < MIN_GRID:
        raise argparse.ArgumentTypeError(
            f"expected an integer >= {MIN_GRID} (the grid samples of a step); got {text!r}")
    return value


def _start_count(text: str) -> int:
    """A number of built-in starts (1 .. 16)."""
    from bipedopt.optimize.starts import builtin_starts

    value, most = _positive_int(text), len(builtin_starts())
    if value > most:
        raise argparse.ArgumentTypeError(f"expected 1 .. {most} (built-in starts); got {text!r}")
    return value


def _port(text: str) -> int:
    try:
        value = int(text)
    except ValueError as err:
        raise argparse.ArgumentTypeError(f"expected a port number; got {text!r}") from err
    if not 1 <= value <= 65535:
        raise argparse.ArgumentTypeError(f"expected a port number in 1..65535; got {text!r}")
    return value


def _non_negative_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError as err:
        raise argparse.ArgumentTypeError(f"expected a number >= 0; got {text!r}") from err
    if not math.isfinite(value) or value < 0:
        raise argparse.ArgumentTypeError(f"expected a number >= 0; got {text!r}")
    return value


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError as err:
        raise argparse.ArgumentTypeError(f"expected a positive number; got {text!r}") from err
    if not math.isfinite(value) or value <= 0:
        raise argparse.ArgumentTypeError(f"expected a positive number; got {text!r}")
    return value


def _formats(text: str) -> tuple[str, ...]:
    formats = tuple(f.strip().lower() for f in text.split(",") if f.strip())
    bad = [f for f in formats if f not in ("png", "svg", "pdf")]
    if not formats or bad:
        raise argparse.ArgumentTypeError(f"expected formats among png,svg,pdf; got {text!r}")
    return formats


class _HelpFormatter(argparse.HelpFormatter):
    """``--help`` shows each option's default: ``(default: X)`` after its help.

    Not for options without one (None), for flags (their default is the flag's
    absence), or where the help already says what the default is.
    """

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        default = action.default
        if (default is None or default is argparse.SUPPRESS or text is argparse.SUPPRESS
                or isinstance(action, argparse._StoreTrueAction | argparse._StoreFalseAction)
                or "default" in text):
            return text
        if isinstance(default, list | tuple) and not default:
            return text  # (a repeatable option given no times: nothing to show)
        if isinstance(default, list | tuple):
            default = (" " if action.nargs in ("+", "*") else ",").join(map(str, default))
        return f"{text} (default: {str(default).replace('%', '%%')})"


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with one subparser per command, in the order ``--help`` lists them."""
    parser = argparse.ArgumentParser(
        prog="bipedopt",
        description="Optimal periodic walking gaits of planar bipeds with feet "
        "(Hobon et al., Robotica 2021).",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    commands = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    solution = _solution_parent(optional=False)
    _add_info(commands)
    _add_optimize(commands)
    _add_verify(commands, solution)
    _add_plot(commands, solution)
    _add_play(commands, solution)
    _add_simulate(commands, solution)
    _add_scales(commands)
    _add_size(commands)
    _add_sweep(commands)
    _add_atlas(commands)
    _add_compile(commands)
    for command in commands.choices.values():
        command.formatter_class = _HelpFormatter
    return parser


def _solution_parent(*, optional: bool) -> argparse.ArgumentParser:
    """The parent parser of every command that reads a saved solution: its ``solution`` argument.

    Args:
        optional: ``info`` summarizes the robot when no file is given, so its argument may be
            omitted (default ``None``); the other commands need a file.
    """
    parent = argparse.ArgumentParser(add_help=False)
    parent.add_argument("solution", metavar="SOL.npz", nargs="?" if optional else None,
                        default=None, help="a solution file saved by `bipedopt optimize --out`"
                        + (" (default: summarize the robot instead)" if optional else ""))
    return parent


def _add_info(commands: argparse._SubParsersAction) -> None:
    """``info [SOL.npz]``: the robot model, or a saved solution."""
    info = commands.add_parser(
        "info", parents=[_solution_parent(optional=True)],
        help="summarize the Hydroid robot model: masses, lengths, actuator limits",
        description="Print the planar Hydroid's masses, segment lengths, foot geometry, "
        "and Table IV actuator limits; given a saved solution, print its result, peak "
        "torques, constraint margins and impacts instead.",
    )
    info.set_defaults(func=_cmd_info)


def _add_optimize(commands: argparse._SubParsersAction) -> None:
    """``optimize``: one gait at one speed, optionally saved, animated and plotted."""
    opt = commands.add_parser(
        "optimize", help="optimize a periodic gait at one speed (default: heel-toe, 0.9 m/s)",
        description="Solve the paper's parametric optimization of one gait at one walking "
        "speed on the planar Hydroid, certify it, print the result. Exit code 0 for an "
        "optimal or infeasible speed (a result), 3 when the solver or certification failed.",
    )
    opt.add_argument("--speed", type=float, default=0.9, help="walking speed [m/s]")
    opt.add_argument("--gait", default="heel-toe",
                     help="heel-toe (gait 2) or flat-foot (gait 1)")
    opt.add_argument("--knots", type=_knots, default=None, metavar="SS,DS",
                     help="spline knots of single and double support (default: the paper's)")
    opt.add_argument("--distribution", default="qp", choices=("qp", "paper"),
                     help="double-support force distribution in the NLP")
    opt.add_argument("--out", default=None, help="save the solution to this .npz file")
    opt.add_argument("--html", default=None, metavar="PAGE.html",
                     help="write a self-contained HTML animation of the walk")
    opt.add_argument("--steps", type=_positive_int, default=4,
                     help="steps shown in the HTML animation")
    opt.add_argument("--figures", default=None, metavar="DIR",
                     help="write the paper's figures (stick, feet, torques, reactions) here")
    opt.add_argument("--quiet", action="store_true", help="no progress lines")
    opt.set_defaults(func=_cmd_optimize)


def _add_scales(commands: argparse._SubParsersAction) -> None:
    """``scales``: the limit scale of each joint (or family) alone at one speed."""
    sc = commands.add_parser(
        "scales", help="which actuator holds a speed back: each joint's limit scale alone",
        description="For each joint kind (hip, knee, ankle: its torque, velocity and power "
        "limits, both legs) or each family (torque, velocity, power), the smallest scale of "
        "that group's limits alone, the others printed, under which the speed is feasible "
        "(inf: none suffices), certified like λ*. Exit code 0 when every scale is known, "
        "3 when a solve failed.",
    )
    sc.add_argument("--speed", type=float, default=0.9, help="walking speed [m/s]")
    sc.add_argument("--gait", default="flat-foot", help="heel-toe (gait 2) or flat-foot (gait 1)")
    sc.add_argument("--by", default="joint", choices=("joint", "family"),
                    help="group the limits by joint kind or by family")
    sc.add_argument("--knots", type=_knots, default=None, metavar="SS,DS",
                    help="spline knots of single and double support (default: the paper's)")
    sc.add_argument("--out", default=None, metavar="FILE",
                    help="write the table to this .csv or .json file")
    sc.add_argument("--quiet", action="store_true", help="no progress lines")
    sc.set_defaults(func=_cmd_scales)


def _add_size(commands: argparse._SubParsersAction) -> None:
    """``size``: actuator limits under which every speed up to a target walks."""
    sz = commands.add_parser(
        "size", help="size the actuators: the smallest limits for every speed up to a target",
        description="The smallest weighted set of per-joint torque, velocity and power "
        "limits (both legs alike) under which every speed up to --speed is feasible, "
        "certified on the sized robot (optimal at every checked speed, not with any binding "
        "limit 2 % lower). Exit code 0 for a certified, uncertified-by-request or "
        "infeasible result, 3 when the sizing or its certification failed.",
    )
    sz.add_argument("--speed", type=float, default=1.0, help="target walking speed [m/s]")
    sz.add_argument("--gait", default="flat-foot", help="heel-toe (gait 2) or flat-foot (gait 1)")
    sz.add_argument("--weight", type=_weight, action="append", default=[], metavar="NAME=W",
                    help="weight of a limit cell, family or joint kind in the objective "
                    "(repeatable; default: 1 each)")
    sz.add_argument("--knots", type=_knots, default=None, metavar="SS,DS",
                    help="spline knots of single and double support (default: the paper's)")
    sz.add_argument("--no-certify", action="store_true",
                    help="skip the solves on the sized robot")
    sz.add_argument("--out", default=None, metavar="FILE",
                    help="write the table to this .csv or .json file")
    sz.add_argument("--quiet", action="store_true", help="no progress lines")
    sz.set_defaults(func=_cmd_size)


def _add_verify(commands: argparse._SubParsersAction, solution: argparse.ArgumentParser) -> None:
    """``verify SOL.npz``: re-certify a saved solution."""
    ver = commands.add_parser(
        "verify", parents=[solution], help="re-certify a saved solution on a dense grid",
        description="Re-evaluate a saved solution with Pinocchio numerics and the ProxSuite "
        "distribution QP on a dense grid and print the certification report. Exit code 0 "
        "when every check passes, 3 when one fails, 1 for an unreadable file.",
    )
    ver.add_argument("--samples", type=_grid_samples, default=2000,
                     help="grid samples per step (at least 100)")
    ver.set_defaults(func=_cmd_verify)


def _add_plot(commands: argparse._SubParsersAction, solution: argparse.ArgumentParser) -> None:
    """``plot SOL.npz``: the paper's figures of a saved solution."""
    plot = commands.add_parser(
        "plot", parents=[solution], help="write the paper's figures of a saved solution",
        description="Write the stick diagram (Figs. 9/10), foot orientations (Figs. "
        "11/13), torques with the Table IV limits (Figs. 12/14) and the ground "
        "reactions of a saved solution.",
    )
    plot.add_argument("--figures", default="figures", metavar="DIR",
                      help="output directory")
    plot.add_argument("--format", type=_formats, default=("png",), metavar="FMT[,FMT]",
                      help="png, svg and/or pdf")
    plot.set_defaults(func=_cmd_plot)


def _add_play(commands: argparse._SubParsersAction, solution: argparse.ArgumentParser) -> None:
    """``play SOL.npz``: meshcat on localhost, or an HTML page."""
    play = commands.add_parser(
        "play", parents=[solution],
        help="play a saved solution in meshcat (or write an HTML page)",
        description="Start a meshcat server on 127.0.0.1 (--host), print its URL and play several "
        "steps of a saved solution (legs swapped every step); keep serving until Ctrl-C. "
        "With --html, write a self-contained animation page instead.",
    )
    play.add_argument("--steps", type=_positive_int, default=4, help="number of steps")
    play.add_argument("--rate", type=_positive_float, default=1.0,
                      help="playback speed, 1 = real time")
    play.add_argument("--no-forces", action="store_true", help="hide the reaction forces")
    play.add_argument("--open", action="store_true", help="open the URL in a web browser")
    play.add_argument("--once", action="store_true",
                      help="play once and stop the server (default: serve until Ctrl-C)")
    play.add_argument("--html", default=None, metavar="PAGE.html",
                      help="write a self-contained HTML animation instead of serving")
    play.add_argument("--host", default="127.0.0.1",
                      help="address the viewer listens on; another than 127.0.0.1 (e.g. "
                      "0.0.0.0, every interface) lets anyone who reaches this machine watch, "
                      "and warns")
    play.add_argument("--port", type=_port, default=None,
                      help="the viewer's web port (default: the first free one from 7000)")
    play.set_defaults(func=_cmd_play)


def _push(text: str):
    """``IMPULSE@TIME`` [N.s, s] -> a :class:`~bipedopt.simulate.Push`."""
    from bipedopt.simulate import Push

    impulse, sep, at = text.partition("@")
    try:
        if not sep:
            raise ValueError
        return Push(float(impulse), float(at))
    except (ValueError, ParameterError) as err:
        raise argparse.ArgumentTypeError(
            f"{text!r} is not IMPULSE@TIME (e.g. 5@0.3: 5 N.s forward at 0.3 s)") from err


def _cmd_simulate(args: argparse.Namespace) -> int:
    """Walk a saved solution in forward simulation; print the outcome (a fall is a result)."""
    from bipedopt.simulate import MassScale, simulate

    sol = _load(args.solution)
    disturbances = list(args.push) + ([MassScale(args.mass_scale)]
                                      if args.mass_scale != 1.0 else [])
    sim = simulate(sol, steps=args.steps, dt=args.dt, controller=args.controller,
                   disturbances=disturbances)
    print(sim)
    kinds = ("step", "touchdown", "liftoff", "impact", "slip") + (("push",) if args.push
                                                                  else ())
    print("events: " + ", ".join(f"{len(sim.events_of(k))} {k}" for k in kinds))
    print("limit use (max |torque| / limit): " + " ".join(
        f"{n} {u:.2f}" for n, u in zip(sol.robot.actuated_joint_names,
                                       sim.limit_use["torque"], strict=True)))
    print(f"{sim.duration:.3f} s simulated in {sim.wall_time:.2f} s "
          f"(real-time factor {sim.real_time_factor:.2f})")
    if args.out:
        print(f"wrote {sim.save(args.out)}")
    if args.html:
        print(f"wrote {sim.to_html(args.html)}")
    if args.play:
        return _serve(functools.partial(sim.play, host=args.host, port=args.port),
                      args.once)
    return 0


def _add_simulate(commands: argparse._SubParsersAction,
                  solution: argparse.ArgumentParser) -> None:
    """``simulate SOL.npz``: forward simulation under the QP controller or open loop."""
    sim = commands.add_parser(
        "simulate", parents=[solution],
        help="walk a saved solution in forward simulation (QP controller or open loop)",
        description="Simulate the gait with rigid contacts (touch-downs, lift-offs, "
        "impacts, slips detected by the simulation) under the ProxSuite tracking QP or "
        "the planned torques alone, with optional pushes and mass mismatch; print the "
        "steps walked, whether and why it fell, the tracking error and the limit use.",
    )
    sim.add_argument("--steps", type=_positive_int, default=20, help="steps to walk")
    sim.add_argument("--dt", type=_positive_float, default=1e-3,
                     help="control period and time step [s]")
    sim.add_argument("--controller", choices=("qp", "open-loop"), default="qp",
                     help="qp (tracking QP) or open-loop (planned torques)")
    sim.add_argument("--push", type=_push, action="append", default=[],
                     metavar="IMPULSE@TIME",
                     help="a push on the trunk along x [N.s] at a time [s]; repeatable")
    sim.add_argument("--mass-scale", type=_positive_float, default=1.0,
                     help="scale every link's mass and inertia in the simulated robot")
    sim.add_argument("--out", default=None, metavar="SIM.npz",
                     help="save the simulation")
    sim.add_argument("--html", default=None, metavar="PAGE.html",
                     help="write a self-contained HTML animation of the walk, the plan "
                     "drawn beside it as a translucent ghost")
    sim.add_argument("--play", action="store_true",
                     help="then play the walk and its ghost in meshcat on 127.0.0.1 (--host) "
                     "and serve until Ctrl-C")
    sim.add_argument("--once", action="store_true",
                     help="with --play: play once and stop the server")
    sim.add_argument("--host", default="127.0.0.1",
                     help="with --play: the address the viewer listens on; another than "
                     "127.0.0.1 lets anyone who reaches this machine watch, and warns")
    sim.add_argument("--port", type=_port, default=None,
                     help="with --play: the viewer's web port (default: the first free one "
                     "from 7000)")
    sim.set_defaults(func=_cmd_simulate)


def _add_sweep(commands: argparse._SubParsersAction) -> None:
    """``sweep``: speed sweeps of one or more gaits (Fig. 8)."""
    sw = commands.add_parser(
        "sweep", help="sweep walking speeds: feasible ranges and the Fig. 8 plot",
        description="Solve each gait over a range of speeds by continuation, relax the "
        "records to a fixed point (every speed solved again from its optimal neighbours), "
        "bisect the ends of the feasible ranges, append every finished point to --out "
        "(re-running with the same --out resumes), and draw the paper's Fig. 8.",
    )
    sw.add_argument("--gait", nargs="+", default=["flat-foot", "heel-toe"],
                    help="gaits to sweep")
    _speed_range(sw, step=0.05)
    sw.add_argument("--resolution", type=_non_negative_float, default=0.005,
                    help="bisect range ends to this width [m/s] (0: no bisection)")
    sw.add_argument("--knots", type=_knots, default=None, metavar="SS,DS",
                    help="spline knots of single and double support (default: the paper's)")
    sw.add_argument("--jobs", type=_positive_int, default=1, help="worker processes")
    sw.add_argument("--out", default=None,
                    help="CSV of the points, appended as each finishes; re-running with it "
                    "resumes (default: none, the points are kept in memory only, and the "
                    "command says so before it starts)")
    sw.add_argument("--plot", default=None, help="write the Fig. 8 plot to this file")
    sw.add_argument("--no-relax", dest="relax", action="store_false",
                    help="keep the chains' records: do not solve every speed again from its "
                    "optimal neighbours until none improves by more than 0.1 %% (relaxation, "
                    "on by default: it removes jumps between independently seeded chains and "
                    "branches) before the range ends are bisected")
    sw.add_argument("--polish", dest="relax", action="store_true", help=argparse.SUPPRESS)
    sw.add_argument("--chain-length", type=_positive_int, default=CHAIN_LENGTH, metavar="N",
                    help="speeds per continuation chain, the work unit; each chain starts "
                    "cold once")
    _seed_starts(sw)
    sw.add_argument("--quiet", action="store_true", help="no progress line")
    sw.set_defaults(func=_cmd_sweep)


def _speeds(args: argparse.Namespace):
    """The speeds of ``--from``, ``--to`` and ``--step`` (a clear error if they make none)."""
    import numpy as np

    from bipedopt.optimize.solve import MAX_SPEED

    if not args.step > 0 or not MAX_SPEED >= args.to >= args.start > 0:
        raise BipedOptError(f"bad speed range --from {args.start} --to {args.to} --step "
                            f"{args.step}: need 0 < from <= to <= {MAX_SPEED:g} m/s and step > 0")
    return np.round(np.arange(args.start, args.to + 1e-9, args.step), 6)


def _speed_range(parser: argparse.ArgumentParser, step: float) -> None:
    """The ``--from``, ``--to`` and ``--step`` arguments of a command over speeds."""
    parser.add_argument("--from", dest="start", type=float, default=0.1,
                        help="lowest speed [m/s]")
    parser.add_argument("--to", type=float, default=1.2, help="highest speed [m/s]")
    parser.add_argument("--step", type=float, default=step, help="speed step [m/s]")


def _seed_starts(parser: argparse.ArgumentParser) -> None:
    """The ``--seed-starts`` argument of a command that sweeps."""
    parser.add_argument("--seed-starts", type=_start_count, default=SEED_STARTS, metavar="K",
                        help="built-in starts (1 .. 16) each chain's cold seed is solved "
                        "from; the best is kept")


def _add_atlas(commands: argparse._SubParsersAction) -> None:
    """``atlas``: the built-in robot's gait atlas, from a relaxed sweep."""
    at = commands.add_parser(
        "atlas", help="build the gait atlas (certified gaits on a speed grid) from a sweep",
        description="Sweep both gaits of the built-in Hydroid over a range of speeds "
        "(continuation, relaxation to a fixed point, range ends bisected), keep the "
        "certified solutions on a coarser grid as an atlas and write it to --out "
        "(default: the package's own, which optimize_gait starts from).",
    )
    _speed_range(at, step=0.01)
    at.add_argument("--jobs", type=_positive_int, default=2, help="worker processes")
    at.add_argument("--out", default=None, help="atlas folder (default: the package's)")
    at.add_argument("--grid", type=float, default=None,
                    help="keep only the solutions at multiples of this speed [m/s] "
                    "(default: every speed the sweep solved)")
    at.add_argument("--sweep", default=None,
                    help="the sweep's CSV (its solutions beside it, in CSV.solutions/): "
                    "resumed or reused if it exists (default: a temporary file)")
    _seed_starts(at)
    at.set_defaults(func=_cmd_atlas)


def _cmd_atlas(args: argparse.Namespace) -> int:
    """Sweep both gaits on a grid, keep the certified solutions as the atlas, write it."""
    import tempfile

    from bipedopt.optimize.atlas import BUILTIN, Atlas
    from bipedopt.optimize.sweep import sweep_gaits

    speeds = _speeds(args)
    with tempfile.TemporaryDirectory(prefix="bipedopt-atlas-") as tmp:
        out = Path(args.sweep) if args.sweep else Path(tmp) / "sweep.csv"
        sweep_gaits(["flat-foot", "heel-toe"], speeds, jobs=args.jobs, out=out,
                    resolution=0.005, progress=False, seed_starts=args.seed_starts)
        atlas = Atlas.from_store(out, grid=args.grid)
    folder = atlas.save(args.out or BUILTIN)
    counts = ", ".join(f"{g} {len(s)}" for g, s in atlas.entries.items())
    print(f"atlas of {counts} solutions in {folder}")
    return 0


def _add_compile(commands: argparse._SubParsersAction) -> None:
    """``compile``: the NLP kernels, into the kernel cache."""
    comp = commands.add_parser(
        "compile", help="compile the NLP kernels once (faster solves afterwards)",
        description="Compile the exact-derivative kernels of each gait's NLPs (the cold "
        "and the sweep's warm transcription) to machine code, into the kernel cache "
        "(BIPEDOPT_CACHE, default ~/.cache/bipedopt), and wait for them. Without this, "
        "they compile in the background the first time a problem needs them.",
    )
    comp.add_argument("--gait", nargs="+", default=["flat-foot", "heel-toe"],
                      help="gaits")
    comp.add_argument("--knots", type=_knots, default=None, metavar="SS,DS",
                      help="spline knots of single and double support (default: the paper's)")
    comp.set_defaults(func=_cmd_compile)


BROKEN_PIPE = 141
"""Exit code when the reader of stdout went away (``bipedopt verify ... | head``): 128 +
SIGPIPE, what a process stopped by that signal reports."""


_SIGNALS: list[int] = []
"""The signals a command was interrupted by (SIGINT, unless :func:`_terminate` ran)."""


def _terminate(signum, frame) -> None:
    """SIGTERM handler: the same interrupt as Ctrl-C (``KeyboardInterrupt``)."""
    _SIGNALS.append(signum)
    raise KeyboardInterrupt(signal.Signals(signum).name)


@contextmanager
def _sigterm_interrupts() -> Iterator[None]:
    """Take SIGTERM as Ctrl-C while a command runs (unless someone else handles it)."""
    main_thread = threading.current_thread() is threading.main_thread()
    if not main_thread or signal.getsignal(signal.SIGTERM) is not signal.SIG_DFL:
        yield
        return
    signal.signal(signal.SIGTERM, _terminate)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, signal.SIG_DFL)


def _interrupted_code() -> int:
    """Exit code of an interrupted command: 128 + the signal's number (130: Ctrl-C)."""
    return 128 + (_SIGNALS[-1] if _SIGNALS else signal.SIGINT)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line ``argv`` (default: ``sys.argv[1:]``) and return the exit code.

    Errors a user can cause, and the system's (a full disk, a folder that cannot be
    written), are one line on stderr with exit code 1; warnings are one line each; a
    closed stdout ends the command quietly (:data:`BROKEN_PIPE`).
    """
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit:  # (--help, a usage error: flushed here, where a closed pipe is caught)
        try:
            sys.stdout.flush()
        except BrokenPipeError:
            _discard_stdout()
        raise
    _SIGNALS.clear()
    try:
        with warnings.catch_warnings(), _sigterm_interrupts():
            warnings.showwarning = _show_warning
            code = args.func(args)
        sys.stdout.flush()  # (here, where a closed pipe is caught, not at exit)
        return code
    except BrokenPipeError:
        _discard_stdout()
        return BROKEN_PIPE
    except BipedOptError as err:
        print(f"{parser.prog}: error: {err}", file=sys.stderr)
        return 1
    except OSError as err:
        print(f"{parser.prog}: error: {err}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        name = signal.Signals(_interrupted_code() - 128).name
        print(f"{parser.prog}: interrupted ({name})", file=sys.stderr)
        return _interrupted_code()


def _show_warning(message, category, filename, lineno, file=None, line=None) -> None:
    """Print a warning as one line, ``bipedopt: warning: ...`` (no source line)."""
    print(f"bipedopt: warning: {message}", file=sys.stderr if file is None else file)


def _discard_stdout() -> None:
    """Point stdout at /dev/null: what is still buffered for a closed pipe goes nowhere.

    Python flushes stdout at exit; to a closed pipe that would print a BrokenPipeError.
    """
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (OSError, ValueError, AttributeError):  # (stdout is no file: a test's)
        pass
