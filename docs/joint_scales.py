"""Compute each joint's limit scale alone near the high end of each gait's feasible range.

Run: ``python docs/joint_scales.py [--out docs/data/joint_scales.csv] [--gait G ...]``
(about 10 min on a shared core; ``--gait``: only those gaits' rows are computed again, the
others kept from ``--out``). For each gait, at a few speeds about the high end of its range
in the docs sweep (docs/data/sweep_0.01.csv), ``limit_scales(v, gait, by="joint")``: the smallest
scale of the hip's, the knee's and the ankle's Table IV limits alone (the others printed)
that makes the speed feasible, with the uniform λ* of the default solve. The rows feed
the Fig. 8 companion plot (``python docs/make_figures.py --no-solve``) and the table of
docs/results.md.
"""

from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path

from bipedopt.optimize.sizing import limit_scales

HERE = Path(__file__).resolve().parent
SPEEDS = {"flat-foot": (0.7, 0.725, 0.75, 0.8, 0.9), "heel-toe": (0.9, 0.935, 0.95, 1.0)}
"""Speeds about each range's high end (flat-foot 0.725, heel-toe 0.935 m/s) [m/s]."""
FIELDS = ("gait", "speed", "group", "scale", "status", "certified")


def rows_at(gait: str, v: float) -> list[dict]:
    """The joint scales of ``gait`` at ``v`` and its uniform λ* (group ``"all"``)."""
    res = limit_scales(v, gait, by="joint")
    print(res.table(), flush=True)
    return [{"gait": gait, "speed": v, **{k: row[k] for k in FIELDS[2:]}}
            for row in res.rows()]


def main(argv: list[str]) -> None:
    """Compute every gait's rows and write them as CSV."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=HERE / "data" / "joint_scales.csv",
                        help="the CSV to write (default: docs/data/joint_scales.csv)")
    parser.add_argument("--gait", nargs="+", choices=list(SPEEDS), default=list(SPEEDS),
                        help="the gaits whose rows are computed (default: both)")
    args = parser.parse_args(argv)
    kept = []
    if set(args.gait) != set(SPEEDS) and args.out.exists():
        with args.out.open(newline="") as f:
            kept = [row for row in csv.DictReader(f) if row["gait"] not in args.gait]
    rows = kept + [row for gait, speeds in SPEEDS.items() if gait in args.gait
                   for v in speeds for row in rows_at(gait, v)]
    rows.sort(key=lambda row: list(SPEEDS).index(row["gait"]))
    with args.out.open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=FIELDS)
        writer.writeheader()
        writer.writerows(rows)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main(sys.argv[1:])
