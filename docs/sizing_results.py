"""Size the actuators for the acceptance speeds, and trade knee against ankle torque.

Run: ``python docs/sizing_results.py [--skip-sizing] [--skip-trade-off] [--gait G]`` (about
40 min on a shared core). Writes

* docs/data/sizing_flat_foot_1.0.csv and docs/data/sizing_heel_toe_1.1.csv:
  ``size_actuators(gait, v_max)`` -- the sized limits, the speeds they bind at, and the
  certification (the sized robot optimal at every checked speed, each binding limit 2 %
  lower not) -- and their tables on stdout;
* docs/data/trade_off.csv and docs/img/trade_off.png: at flat-foot 0.9 m/s the least ankle
  torque limit for each knee torque limit, every other limit printed (``trade_off``): the
  two joints whose upgrade alone is the cheapest there (docs/sizing.md).
"""

from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path

import numpy as np

from bipedopt.optimize.sizing import size_actuators, trade_off
from bipedopt.viz import plot_trade_off

HERE = Path(__file__).resolve().parent
TARGETS = (("flat-foot", 1.0), ("heel-toe", 1.1))
TRADE_SPEED = 0.9  # [m/s] flat-foot, infeasible under the printed limits (λ* 1.23)
KNEE_SCALES = np.round(np.linspace(1.9, 1.0, 7), 3)  # (high to low: each warm from the last)


def sizing(targets=TARGETS) -> None:
    """``size_actuators`` for each target, its table printed and saved."""
    for gait, v in targets:
        res = size_actuators(gait, v)
        print(res.table(), flush=True)
        name = f"sizing_{gait.replace('-', '_')}_{v:.1f}.csv"
        print(f"wrote {res.save(HERE / 'data' / name)}")


def trade() -> None:
    """The knee-hip torque trade-off at flat-foot :data:`TRADE_SPEED`."""
    res = trade_off("flat-foot", TRADE_SPEED, KNEE_SCALES, "torque.knee", "torque.ankle")
    path = HERE / "data" / "trade_off.csv"
    with path.open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow([res.x_cell, res.y_cell, "status"])
        writer.writerows(zip(res.x, res.y, res.status, strict=True))
    print(f"wrote {path}")
    plot_trade_off(res, path=HERE / "img" / "trade_off.png")
    print(f"wrote {HERE / 'img' / 'trade_off.png'}")


def main(argv: list[str]) -> None:
    """Run the parts not skipped."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--skip-sizing", action="store_true", help="no size_actuators runs")
    parser.add_argument("--skip-trade-off", action="store_true", help="no trade-off curve")
    parser.add_argument("--gait", choices=[g for g, _ in TARGETS], default=None,
                        help="size this gait's target only (default: both)")
    args = parser.parse_args(argv)
    if not args.skip_sizing:
        sizing([t for t in TARGETS if args.gait in (None, t[0])])
    if not args.skip_trade_off:
        trade()


if __name__ == "__main__":
    main(sys.argv[1:])
