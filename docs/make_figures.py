"""Regenerate the 0.9 m/s solution files and the README's figures.

Run from anywhere: ``python docs/make_figures.py [--no-solve] [--solution SOL.npz]
[--out DIR]``. The steps:

1. solve both gaits at 0.9 m/s from the built-in guess (``optimize_gait(0.9, gait, atlas=False)``)
   and save them to docs/data/flat_foot_0.9.npz and docs/data/heel_toe_0.9.npz, the
   files of the 0.9 m/s table of docs/results.md (``python docs/solution_summary.py``);
   ``--no-solve`` keeps the saved files;
2. draw the four figures of ``bipedopt.viz`` (stick, feet, torques, reactions) of the
   heel-toe gait (or of ``--solution``) into docs/img/heel_toe_0.9/ (or ``--out``);
3. take ``walk.png``, a headless-Chromium screenshot of the self-contained meshcat page
   (needs ``chromium``; skipped with a message otherwise);
4. draw the Fig. 8 companion, docs/img/fig8_scales.png: λ*(v) of the docs sweep
   (docs/data/sweep_0.01.csv) and each joint's limit scale alone about the ranges' ends
   (docs/data/joint_scales.csv, from ``python docs/joint_scales.py``).
"""

from __future__ import annotations

import argparse
import csv
import sys
import tempfile
from pathlib import Path

from bipedopt import SweepResult, load_solution, optimize_gait
from bipedopt.viz import find_chromium, plot_limit_scales, save_figures, screenshot, to_html

HERE = Path(__file__).resolve().parent
SPEED = 0.9  # [m/s] the speed the paper details (its Figs. 9-14)
GAITS = ("flat-foot", "heel-toe")
FIGURE_GAIT = "heel-toe"


def solution_path(gait: str) -> Path:
    """docs/data/<gait>_0.9.npz, e.g. docs/data/heel_toe_0.9.npz."""
    return HERE / "data" / f"{gait.replace('-', '_')}_{SPEED:g}.npz"


def solve_and_save() -> None:
    """Solve each gait at ``SPEED`` from the built-in guess and save it."""
    for gait in GAITS:
        sol = optimize_gait(SPEED, gait, atlas=False)  # (the cold path: the built-in guess)
        print(f"{sol}: saved {sol.save(solution_path(gait))}", flush=True)


def draw_figures(source: Path, out: Path) -> None:
    """The four ``bipedopt.viz`` figures of the solution in ``source``, into ``out``."""
    sol = load_solution(source)
    print(sol)
    for path in save_figures(sol, out, dpi=100):
        print(f"wrote {path}")
    if find_chromium() is None:
        print("no chromium: walk.png not regenerated (apt-get install chromium)")
        return
    with tempfile.TemporaryDirectory() as tmp:
        page = to_html(sol, Path(tmp) / "walk.html", steps=4, aspect=900 / 420)
        # paused at 0.95 s of animation: double support of the third step
        png = screenshot(f"{page.as_uri()}#t=0.95", out / "walk.png", width=900, height=420)
    print(f"wrote {png}")


def draw_scales_figure(out: Path = HERE / "img" / "fig8_scales.png") -> None:
    """The Fig. 8 companion: λ*(v) of the docs sweep and the joint scales near its ends."""
    sweeps = [SweepResult.load(HERE / "data" / "sweep_0.01.csv", g) for g in GAITS]
    with (HERE / "data" / "joint_scales.csv").open() as f:
        rows = list(csv.DictReader(f))
    fig = plot_limit_scales(sweeps, rows, path=out)
    fig.axes[0].set_xlim(0.5, 1.05)
    fig.savefig(out, dpi=120, bbox_inches="tight")
    print(f"wrote {out}")


def main(argv: list[str]) -> None:
    """Solve and save (unless ``--no-solve``), then draw the figures."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--no-solve", action="store_true",
                        help="draw from the saved solution files, do not solve again")
    parser.add_argument("--solution", type=Path, default=solution_path(FIGURE_GAIT),
                        help="the solution to draw (default: docs/data/heel_toe_0.9.npz)")
    parser.add_argument("--out", type=Path, default=HERE / "img" / "heel_toe_0.9",
                        help="the figures' folder (default: docs/img/heel_toe_0.9)")
    args = parser.parse_args(argv)
    if not args.no_solve:
        solve_and_save()
    draw_figures(args.solution, args.out)
    draw_scales_figure()


if __name__ == "__main__":
    main(sys.argv[1:])
