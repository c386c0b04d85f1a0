"""Talos reduced to its sagittal plane: optimize a flat-foot gait at 0.5 m/s and show it.

Run: ``python examples/05_talos.py [--speed 0.5] [--gait flat-foot] [--html talos.html]``
(flat-foot: under a minute on 2 cores). ``--quick``: no optimization -- the certified
solution saved in docs/data/talos_flat_foot_0.5.npz is loaded and written as a page.
``python examples/05_talos.py --out docs/data/talos_flat_foot_0.5.npz`` regenerates
that file with the installed solver.
"""

import argparse
from pathlib import Path

from bipedopt import load_solution, optimize_gait
from bipedopt.robot import load_example

SAVED = Path(__file__).resolve().parent.parent / "docs" / "data" / "talos_flat_foot_0.5.npz"


def start(gait: str):
    """The start of the solve: the saved certified gait of ``gait``, else the built-in guess.

    A certified gait of the same robot and gait is a neighbour warm start (as a sweep's
    chains use): the cost solve at the printed limits begins next to an optimum, with
    its multipliers, and takes a few iterations. From the built-in guess, a kinematic
    reference step, IPOPT reaches the same Talos flat-foot optimum only after more
    iterations than a cost solve may take (``bipedopt.optimize.ipopt.COST_ITERATIONS``),
    so ``optimize_gait`` from it ends ``"failed"``.
    """
    saved = load_solution(SAVED)
    return saved if saved.gait == gait else None


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--speed", type=float, default=0.5, help="walking speed [m/s]")
    parser.add_argument("--gait", default="flat-foot", help="flat-foot or heel-toe")
    parser.add_argument("--html", default="talos.html", help="page to write")
    parser.add_argument("--out", default="talos.npz", help="where to save the solution")
    parser.add_argument("--quick", action="store_true", help="load the saved solution")
    args = parser.parse_args()

    # 1. The robot: example-robot-data's Talos, hip/knee/ankle pitch kept, the rest locked.
    talos = load_example("talos")
    print(talos.info())

    # 2. The gait: the paper's parametric optimization, certified (or the saved one).
    if args.quick:
        sol = load_solution(SAVED)
    else:
        sol = optimize_gait(args.speed, args.gait, robot=talos,
                            initial_guess=start(args.gait))
        print(f"saved {sol.save(args.out)}")
    print(sol)
    print(f"cost {sol.cost:.1f}, d {sol.step_length:.3f} m, T_DS {sol.ds_duration:.3f} s, "
          f"limit scale {sol.limit_scale:.3f}")
    if sol.report is not None:
        print(sol.report)

    # 3. A self-contained page of four steps with Talos's meshes.
    print(f"wrote {sol.to_html(args.html, steps=2 if args.quick else 4)}")


if __name__ == "__main__":
    main()
