"""The paper's figures of a saved gait: stick diagram, foot angles, torques, reactions.

Run: ``python examples/04_figures.py [SOL.npz] [--out figures/]``. Figs. 9/10 (stick
diagram), 11/13 (qf1, qf2), 12/14 (torques with the Table IV limits) and the ground
reactions (forces, friction ratio vs mu, CoP in the sole). Default solution: the
certified heel-toe gait at 0.9 m/s in docs/data/. ``--quick``: low resolution.
"""

import argparse
from pathlib import Path

from bipedopt import load_solution

DEFAULT = Path(__file__).resolve().parent.parent / "docs" / "data" / "heel_toe_0.9.npz"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("solution", nargs="?", default=str(DEFAULT), help="a saved .npz")
    parser.add_argument("--out", default="figures", help="output directory")
    parser.add_argument("--quick", action="store_true", help="low-resolution images")
    args = parser.parse_args()
    dpi = 60 if args.quick else 150
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)

    # 1. Load the step.
    sol = load_solution(args.solution)
    print(sol)

    # 2. Each method returns a matplotlib Figure; save or restyle it.
    figures = {
        "stick": sol.plot_stick(count=12),  # Figs. 9/10
        "feet": sol.plot_feet(),            # Figs. 11/13
        "torques": sol.plot_torques(),      # Figs. 12/14, Table IV limits dashed
        "reactions": sol.plot_reactions(),  # f_z, f_x, |f_x|/f_z vs mu, CoP vs heel/toe
    }
    for name, fig in figures.items():
        path = out / f"{name}.png"
        fig.savefig(path, dpi=dpi)
        print(f"wrote {path}")


if __name__ == "__main__":
    main()
