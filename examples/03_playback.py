"""Watch a saved gait walk: meshcat on localhost, and a self-contained HTML page.

Run: ``python examples/03_playback.py [SOL.npz] [--steps 4]``; open the printed URL
(the server runs until Ctrl-C), or open ``walk.html`` in any browser, no server
needed (``walk.html#t=0.5`` opens paused at 0.5 s). Default solution: the certified
heel-toe gait at 0.9 m/s in docs/data/. ``--quick``: one step, stop at once.
"""

import argparse
import time
from pathlib import Path

from bipedopt import load_solution

DEFAULT = Path(__file__).resolve().parent.parent / "docs" / "data" / "heel_toe_0.9.npz"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("solution", nargs="?", default=str(DEFAULT), help="a saved .npz")
    parser.add_argument("--steps", type=int, default=4, help="number of steps")
    parser.add_argument("--html", default="walk.html", help="page to write")
    parser.add_argument("--quick", action="store_true", help="one step, do not keep serving")
    args = parser.parse_args()
    steps = 1 if args.quick else args.steps

    # 1. Load the step; playback stitches `steps` steps, swapping the legs (eq. 7).
    sol = load_solution(args.solution)
    print(sol)

    # 2. The page: meshcat's viewer and the animation in one HTML file.
    print(f"wrote {sol.to_html(args.html, steps=steps)}")

    # 3. Live: a meshcat server on localhost; the walk is streamed, then kept as an
    #    animation that the viewer's "Animations" panel replays.
    player = sol.play(steps=steps, rate=0.5)
    try:
        while not args.quick:
            time.sleep(1.0)
    except KeyboardInterrupt:
        pass
    finally:
        player.close()


if __name__ == "__main__":
    main()
