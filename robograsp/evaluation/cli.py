"""`robograsp eval`: the closed-loop evaluation command line."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from robograsp.errors import ConfigError
from robograsp.evaluation.reproduce_plan import TASKS
from robograsp.policies.config import BOX_CONDITIONING
from robograsp.tasks.registry import TASK_NAMES
# Not from evaluation.evaluate, which imports torch, MuJoCo and the detector: every
# `robograsp` command parses this module, and most of them need none of those.
from robograsp.tasks.seeding import DEFAULT_EVAL_SEED as DEFAULT_SEED


def _cmd_eval(args: argparse.Namespace) -> int:
    from robograsp.evaluation.evaluate import EvalConfig, dump_json, evaluate, print_report

    cfg = EvalConfig(checkpoint=args.checkpoint, task=args.task, episodes=args.episodes,
                     target=args.target, detector=args.detector, seed=args.seed,
                     video_dir=args.video, max_seconds=args.max_seconds, device=args.device,
                     inference_steps=args.inference_steps, action_steps=args.action_steps,
                     gripper=args.gripper, box_guidance=args.box_guidance,
                     placements=args.placements)
    result = evaluate(cfg, progress=None if not args.json else False)
    if args.out is not None:
        dump_json(result, args.out)
    if args.json:
        print(json.dumps(result.to_json()))
    else:
        print_report(result)
    return 0


def _cmd_compare(args: argparse.Namespace) -> int:
    from robograsp.evaluation.compare import Report, compare, format_table

    more = [(Report.load(x), Report.load(y)) for x, y in args.more or ()]
    c = compare(Report.load(args.a), Report.load(args.b), more)
    print(json.dumps(c.to_json()) if args.json else format_table(c))
    return 0


def _cmd_reproduce(args: argparse.Namespace) -> int:
    from robograsp.evaluation.reproduce import Pipeline
    from robograsp.evaluation.reproduce_plan import get_preset

    from dataclasses import replace

    preset = get_preset(args.preset)
    if args.parallel is not None:
        preset = replace(preset, parallel=args.parallel)
    if args.box_conditioning is not None:
        preset = replace(preset, box_conditioning=args.box_conditioning)
    if args.box_angle:
        preset = replace(preset, box_angle=True)
    if args.box_grasp_type:
        preset = replace(preset, box_grasp_type=True)
    if args.policy_steps is not None:
        if args.policy_steps < 1:
            raise ConfigError(f"--policy-steps must be >= 1, got {args.policy_steps}")
        preset = replace(preset, policy_steps=args.policy_steps)
    if args.box_guidance is not None:
        preset = replace(preset, box_guidance=args.box_guidance)  # checked by the preset
    report = Pipeline(args.out, preset, tuple(args.tasks)).run()
    print(report)
    return 0


def add_eval_commands(sub: argparse._SubParsersAction) -> None:
    e = sub.add_parser("eval", help="closed-loop rollouts of a policy in the twin: TSR, GSR",
                       description="Run N seeded rollouts of a checkpoint; the same --seed "
                       "gives every model the same placements.")
    e.add_argument("--checkpoint", required=True, type=Path, help="run folder or .pt file")
    e.add_argument("--task", required=True, choices=list(TASK_NAMES))
    e.add_argument("--target", default=None, help="one target (default: all, round-robin)")
    e.add_argument("--episodes", type=int, default=10)
    e.add_argument("--detector", type=Path, default=None,
                   help="YOLO weights for RoboGrasp's live grasp box (default: the "
                   "simulator's ground-truth box; PickGoods uses the prompt box)")
    e.add_argument("--seed", type=int, default=DEFAULT_SEED)
    e.add_argument("--placements", default="seen", choices=["seen", "held-out"],
                   help="seen: the paper's layouts with fresh jitter; held-out: layouts "
                   "shifted into regions no demo used (default: seen)")
    e.add_argument("--video", type=Path, default=None, help="folder for one MP4 per rollout")
    e.add_argument("--max-seconds", type=float, default=15.0, help="time limit per rollout")
    e.add_argument("--device", default="cpu")
    e.add_argument("--inference-steps", type=int, default=None,
                   help="DDIM steps per action chunk (default: the checkpoint's)")
    e.add_argument("--action-steps", type=int, default=None,
                   help="actions executed per predicted chunk before replanning (default: "
                   "the checkpoint's n_action_steps)")
    e.add_argument("--gripper", choices=["latch", "raw"], default="latch",
                   help="latch: a closing command holds until it clearly opens (the "
                   "default, as in the app); raw: the model's command as predicted")
    e.add_argument("--box-guidance", type=float, default=1.0,
                   help="classifier-free guidance on the grasp box (RoboGrasp): 1 samples "
                   "as trained (default), 0 as without a box, > 1 leans harder on it")
    e.add_argument("--out", type=Path, default=None, help="also write the JSON report here")
    e.add_argument("--json", action="store_true", help="print a final JSON line")
    e.set_defaults(handler=_cmd_eval)

    c = sub.add_parser("compare", help="two eval reports side by side: Wilson intervals, "
                       "Fisher, and McNemar paired by placement",
                       description="Compare two `robograsp eval --out` reports of one task: "
                       "each TSR with its Wilson 95 % interval, Fisher's exact test on the "
                       "pooled rates and, when both met the same placements, McNemar's "
                       "exact test on the rollouts paired by placement.")
    c.add_argument("a", type=Path, help="report A (eval --out)")
    c.add_argument("b", type=Path, help="report B, of the same task")
    c.add_argument("--and", dest="more", nargs=2, type=Path, action="append",
                   metavar=("A2", "B2"), help="another pair to pool with A and B (the "
                   "next training seed's reports, on its own placements); repeatable")
    c.add_argument("--json", action="store_true", help="one JSON object instead of a table")
    c.set_defaults(handler=_cmd_compare)

    r = sub.add_parser("reproduce", help="the paper's DP vs RoboGrasp ablation, end to end",
                       description="Collect demos in the paper's proportions, train the "
                       "detector, auto-label, train DP and RoboGrasp, evaluate both on the "
                       "same placements, write results.md/.csv and charts. Resumable: rerun "
                       "the same command to continue.")
    r.add_argument("--preset", default="cpu", choices=["quick", "cpu", "paper"])
    r.add_argument("--out", type=Path, required=True)
    r.add_argument("--tasks", nargs="+", default=list(TASKS), choices=list(TASKS))
    r.add_argument("--parallel", type=int, default=None,
                   help="train / eval subprocesses at once (default: the preset's)")
    r.add_argument("--box-conditioning", choices=BOX_CONDITIONING, default=None,
                   help="how RoboGrasp reads its box (train --box-conditioning; default: "
                   "the preset's)")
    r.add_argument("--box-angle", action="store_true",
                   help="on wrist-yaw tasks (pick_cup_yaw) RoboGrasp also reads the box's "
                   "angle (train --box-angle), from an oriented detector (export --obb)")
    r.add_argument("--policy-steps", type=int, default=None,
                   help="training steps of every DP and RoboGrasp run (default: the "
                   "preset's; cpu: 1000). Recorded with the preset, so a folder is resumed "
                   "only with the same value")
    r.add_argument("--box-grasp-type", action="store_true",
                   help="RoboGrasp also reads the grasp strategy of the box's class "
                   "(train --box-grasp-type)")
    r.add_argument("--box-guidance", type=float, default=None, metavar="W",
                   help="RoboGrasp's rollouts sample with classifier-free guidance W on the "
                   "box (eval --box-guidance; default 1: as trained). Recorded with the "
                   "preset, like --policy-steps")
    r.set_defaults(handler=_cmd_reproduce)
