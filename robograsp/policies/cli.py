"""`robograsp train`: the policy-training command line."""

from __future__ import annotations

import argparse
import json
import os
from datetime import datetime
from pathlib import Path

from robograsp.policies.config import (
    BOX_CONDITIONING,
    BOX_SOURCES,
    PRECISIONS,
    PRESETS,
    preset,
    with_overrides,
)
from robograsp.policies.registry import policy_names


def _cmd_train(args: argparse.Namespace) -> int:
    import torch  # noqa: F401  (keeps `robograsp --help` fast)

    from robograsp.policies.train import train_policy

    chosen = preset(args.preset, args.policy)
    policy_cfg = with_overrides(chosen.policy, box_source=args.box_source,
                                box_conditioning=args.box_conditioning,
                                box_angle=True if args.box_angle else None,
                                box_grasp_type=True if args.box_grasp_type else None,
                                num_inference_steps=args.inference_steps)
    train_cfg = with_overrides(chosen.train, steps=args.steps, batch_size=args.batch_size,
                               lr=args.lr, seed=args.seed, num_threads=args.threads,
                               checkpoint_every=args.checkpoint_every,
                               precision=args.precision,
                               channels_last=True if args.channels_last else None)
    out = args.out or Path("runs") / (f"{args.policy}_{args.preset}_"
                                      f"{datetime.now().strftime('%Y%m%dT%H%M%S')}")
    result = train_policy(args.data, policy_cfg, train_cfg, out, resume=args.resume,
                          device=args.device, backbone_weights=args.backbone_weights,
                          include_failures=args.include_failures,
                          progress=None if not args.json else False)
    if os.environ.get("RANK", "0") != "0":
        return 0  # under torchrun, rank 0 reports for the run
    if args.json:
        print(json.dumps(result.to_json()))
    else:
        print(f"trained {result.extras['policy']} for {result.steps} steps on "
              f"{result.episodes} episodes ({result.samples} samples) in {result.wall_s:.0f} s; "
              f"loss {result.final_loss:.4f}; checkpoint {result.checkpoint}")
    return 0


def add_policy_commands(sub: argparse._SubParsersAction) -> None:
    t = sub.add_parser("train", help="train a policy (dp, robograsp or a registered one)",
                       description="Train a policy on recorded episodes. Writes a run "
                       "folder: config.json, metrics.jsonl, checkpoints/step_N.pt, last.pt.")
    t.add_argument("--policy", required=True, choices=policy_names(),
                   help="a registered policy (robograsp/policies/registry.py)")
    t.add_argument("--data", required=True, nargs="+", type=Path,
                   help="episode folders or files (searched recursively)")
    t.add_argument("--preset", default="cpu", choices=PRESETS,
                   help="quick: CI smoke; cpu: 2-core laptop; paper: the paper's sizes (GPU)")
    t.add_argument("--steps", type=int, default=None, help="optimiser steps (preset default)")
    t.add_argument("--out", type=Path, default=None, help="run folder (default runs/<name>)")
    t.add_argument("--resume", action="store_true", help="continue the run in --out exactly")
    t.add_argument("--batch-size", type=int, default=None)
    t.add_argument("--lr", type=float, default=None)
    t.add_argument("--seed", type=int, default=None)
    t.add_argument("--checkpoint-every", type=int, default=None)
    t.add_argument("--box-source", choices=BOX_SOURCES, default=None,
                   help="grasp boxes to train on: pred (detector labels), gt, auto (default)")
    t.add_argument("--box-conditioning", choices=BOX_CONDITIONING, default=None,
                   help="how RoboGrasp reads the box: sum (the paper's, added to the "
                   "observation token; default) or token (its own token per step)")
    t.add_argument("--box-angle", action="store_true",
                   help="RoboGrasp also reads the grasp box's angle (wrist-yaw tasks): needs "
                   "oriented boxes, grasp_obb (gt) or grasp_obb_pred (an oriented detector's "
                   "labels), and the same at run time")
    t.add_argument("--box-grasp-type", action="store_true",
                   help="RoboGrasp also reads the grasp strategy of the box's class (handle, "
                   "wall, diameter), shared by every class grasped that way")
    t.add_argument("--inference-steps", type=int, default=None, help="DDIM steps at act()")
    t.add_argument("--device", default=None, help="cpu, cuda, cuda:1 (default: cuda if any)")
    t.add_argument("--threads", type=int, default=None,
                   help="torch CPU threads (default: all cores; use 1 on a busy machine)")
    t.add_argument("--backbone-weights", type=Path, default=None,
                   help="local torchvision ResNet weights (nothing is downloaded)")
    t.add_argument("--precision", choices=PRECISIONS, default=None,
                   help="bf16: autocast convolutions and matmuls to bfloat16 (about 1.6x "
                   "faster on CPUs with AMX/AVX512-BF16, about 10x slower without); auto: bf16 "
                   "where the device has it natively, else fp32 (default: the preset's, fp32)")
    t.add_argument("--channels-last", action="store_true",
                   help="NHWC convolutions (faster with oneDNN on CPU)")
    t.add_argument("--include-failures", action="store_true",
                   help="also train on episodes whose success attr is false")
    t.add_argument("--json", action="store_true", help="print a final JSON line")
    t.set_defaults(handler=_cmd_train)
