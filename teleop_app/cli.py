"""`teleop-app`: the data-collection app.

The Viser dashboard and the WebXR bridge are not built yet (issue 3). Until then,
`teleop-app --sim` rehearses the collection pipeline on the MuJoCo twin: it records a few
scripted demonstrations through the same twin, IK controller and episode writer the
dashboard will use, checks them, and prints where they are.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from robograsp.errors import RoboGraspError


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="teleop-app", description=__doc__.splitlines()[0])
    p.add_argument("--sim", action="store_true", help="use the MuJoCo twin as the robot")
    p.add_argument("--task", default="pick_cup", choices=["pick_big", "pick_cup", "pick_goods"])
    p.add_argument("--episodes", type=int, default=3, help="demos to record in the rehearsal")
    p.add_argument("--out", type=Path, default=Path("recordings"))
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if not args.sim:
        print("teleop-app: only --sim is available so far (real arm: see issue 7)",
              file=sys.stderr)
        return 2
    from robograsp.collect import CollectConfig, collect
    from robograsp.data.check import check_dataset

    try:
        print(f"teleop-app --sim: the dashboard is not built yet; recording {args.episodes} "
              f"scripted {args.task} demos on the twin instead")
        result = collect(CollectConfig(task=args.task, episodes=args.episodes, out=args.out))
        report = check_dataset(args.out)
    except RoboGraspError as exc:
        print(f"teleop-app: error: {exc}", file=sys.stderr)
        return 2
    print(f"{result.successes}/{result.episodes} demos succeeded; saved:")
    for path in result.paths:
        print(f"  {path}")
    print(f"dataset check of {args.out}: {len(report.good)} good, {len(report.bad)} bad")
    return 0 if report.ok else 1


if __name__ == "__main__":
    sys.exit(main())
