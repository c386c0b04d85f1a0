"""Regenerate the README's figures of a saved gait: docs/img/heel_toe_0.9/*.png.

Run from anywhere: ``python docs/make_figures.py [SOL.npz] [OUT_DIR]`` (defaults:
docs/data/heel_toe_0.9.npz, the certified heel-toe gait at 0.9 m/s, and
docs/img/heel_toe_0.9/). Writes the four figures of ``bipedopt.viz`` (stick, feet,
torques, reactions) and ``walk.png``, a headless-Chromium screenshot of the
self-contained meshcat page (needs ``chromium``; skipped with a message otherwise).
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

from bipedopt import load_solution
from bipedopt.viz import find_chromium, save_figures, screenshot, to_html

HERE = Path(__file__).resolve().parent


def main(argv: list[str]) -> None:
    """Write the figures of ``argv[0]`` (a solution file) into ``argv[1]``."""
    source = Path(argv[0]) if argv else HERE / "data" / "heel_toe_0.9.npz"
    out = Path(argv[1]) if len(argv) > 1 else HERE / "img" / "heel_toe_0.9"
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


if __name__ == "__main__":
    main(sys.argv[1:])
