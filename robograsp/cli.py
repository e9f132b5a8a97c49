"""The `robograsp` command line: the one place its subcommands and options are declared.

Each subcommand parses into a config dataclass and calls a plain function, which the tests
call directly. Errors derived from RoboGraspError print one line and exit with status 2.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

from robograsp.data.curate_cli import add_curation_commands
from robograsp.errors import RoboGraspError
from robograsp.evaluation.cli import add_eval_commands
from robograsp.nodes.cli import add_node_commands
from robograsp.policies.cli import add_policy_commands
from robograsp.tasks.registry import TASK_NAMES

Handler = Callable[[argparse.Namespace], int]


def _cmd_collect(args: argparse.Namespace) -> int:
    from robograsp.collect import CollectConfig, collect
    from robograsp.sim.scene import SceneConfig

    cfg = CollectConfig(
        task=args.task, episodes=args.episodes, out=args.out, seed=args.seed,
        target=args.target, placement=args.placement, robot=args.robot, fps=args.fps,
        record=not args.no_record,
        scene=SceneConfig(image_width=args.width, image_height=args.height),
    )
    result = collect(cfg)
    summary = result.to_json()
    if args.json:
        summary.pop("files")
        print(json.dumps(summary))
    else:
        print(f"{result.successes}/{result.episodes} expert episodes succeeded")
        for name, s in result.per_target.items():
            gsr = 100.0 * s.grasp_successes / s.grasp_attempts if s.grasp_attempts else 0.0
            print(f"  {name:28s} TSR {100.0 * s.successes / s.episodes:5.1f}%  GSR {gsr:5.1f}%"
                  f"  ({s.episodes} episodes)")
        if result.paths:
            print(f"saved {len(result.paths)} episodes to {cfg.out.resolve()}")
    return 0


def _cmd_dataset_check(args: argparse.Namespace) -> int:
    from robograsp.data.check import check_dataset

    report = check_dataset(args.dir, decode_images=not args.no_images)
    if args.json:
        print(json.dumps(report.to_json()))
    else:
        for path, problems in report.bad.items():
            for problem in problems:
                print(f"BAD {problem}" if str(path) in problem else f"BAD {path}: {problem}")
        for path in report.partial:
            print(f"INCOMPLETE {path} (an episode still being written, or left by a crash)")
        print(f"{len(report.good)} good, {len(report.bad)} bad, {len(report.partial)} incomplete")
    return 0 if report.ok else 1


def _cmd_dataset_info(args: argparse.Namespace) -> int:
    from robograsp.data.check import dataset_info

    info = dataset_info(args.dir)
    if args.json:
        print(json.dumps(info))
    else:
        for key, value in info.items():
            print(f"{key:>14}: {value}")
    return 0


def _cmd_dataset_export(args: argparse.Namespace) -> int:
    from robograsp.data.export import (
        LeRobotExportConfig,
        RobomimicExportConfig,
        export_lerobot,
        export_robomimic,
    )
    from robograsp.errors import ConfigError, EpisodeError

    show = sys.stderr.isatty()
    try:
        if args.format == "lerobot":
            result = export_lerobot(LeRobotExportConfig(
                root=args.dir, out=args.out, repo_id=args.repo_id, codec=args.codec or "h264",
                fps=args.fps), progress=show)
        else:
            for opt in ("repo_id", "codec"):
                if getattr(args, opt) is not None:
                    raise ConfigError(f"--{opt.replace('_', '-')} applies to --format lerobot "
                                      "only")
            result = export_robomimic(RobomimicExportConfig(root=args.dir, out=args.out,
                                                            fps=args.fps), progress=show)
    except EpisodeError as exc:  # a bad or inconsistent input file: named, exit 1
        print(f"robograsp: error: {exc}", file=sys.stderr)
        return 1
    if args.json:
        print(json.dumps(result.to_json()))
    else:
        print(f"exported {result.episodes} episodes ({result.frames} frames, "
              f"{len(result.tasks)} tasks) as {result.format} to {result.out}")
    return 0


def _cmd_dataset_import(args: argparse.Namespace) -> int:
    from robograsp.data.export.lerobot_import import LeRobotImportConfig, import_lerobot
    from robograsp.errors import EpisodeError

    try:
        result = import_lerobot(LeRobotImportConfig(src=args.src, out=args.out),
                                progress=sys.stderr.isatty())
    except EpisodeError as exc:  # a bad source dataset or a required feature missing: exit 1
        print(f"robograsp: error: {exc}", file=sys.stderr)
        return 1
    if args.json:
        print(json.dumps(result.to_json()))
    else:
        print(f"imported {result.episodes} episodes ({result.frames} frames, "
              f"{len(result.tasks)} tasks) from {result.format} to {result.out}")
    return 0


def _cmd_detector_export(args: argparse.Namespace) -> int:
    from robograsp.detection.export import ExportConfig, export_yolo_dataset

    result = export_yolo_dataset(ExportConfig(dirs=tuple(args.dirs), out=args.out,
                                              frames=args.frames, camera=args.camera,
                                              seed=args.seed, obb=args.obb),
                                 progress=sys.stderr.isatty())
    summary = result.to_json()
    print(json.dumps(summary) if args.json else
          f"wrote {summary['train_frames']} train / {summary['val_frames']} val frames "
          f"({summary['train_episodes']} / {summary['val_episodes']} episodes) to "
          f"{result.data_yaml}")
    return 0


def _cmd_detector_train(args: argparse.Namespace) -> int:
    from robograsp.detection.train import DetectorTrainConfig, train_detector

    cfg = DetectorTrainConfig(data=args.data, out=args.out, model=args.model,
                              weights=args.weights, epochs=args.epochs, imgsz=args.imgsz,
                              batch=args.batch, device=args.device, seed=args.seed)
    result = train_detector(cfg, verbose=not args.json)
    summary = result.to_json()
    print(json.dumps(summary) if args.json else
          f"mAP50 {result.map50:.4f}  mAP50-95 {result.map50_95:.4f}  "
          f"({result.epochs} epochs, {result.seconds:.0f} s) -> {result.weights}")
    return 0


def _cmd_detector_label(args: argparse.Namespace) -> int:
    from robograsp.detection.label import label_episodes

    result = label_episodes(args.dir, args.weights, camera=args.camera, batch=args.batch,
                            device=args.device, progress=sys.stderr.isatty())
    summary = result.to_json()
    print(json.dumps(summary) if args.json else
          f"labelled {result.frames} frames of {result.episodes} episodes "
          f"({100 * summary['detected_fraction']:.1f}% with a box)")
    return 0


def _cmd_detector_label_ui(args: argparse.Namespace) -> int:
    from robograsp.detection.label_ui import LabelUIConfig, serve

    serve(LabelUIConfig(dirs=tuple(args.dirs), out=args.out, frames=args.frames,
                        camera=args.camera, port=args.port, obb=args.obb,
                        classes=tuple(args.classes.split(",")) if args.classes else None))
    return 0


def _add_detector(sub: argparse._SubParsersAction) -> None:
    d = sub.add_parser("detector", help="grasp-box detector: export, train, label")
    dsub = d.add_subparsers(dest="detector_command", required=True)
    e = dsub.add_parser("export", help="episodes -> an Ultralytics dataset (split by episode)")
    e.add_argument("dirs", type=Path, nargs="+")
    e.add_argument("--out", type=Path, required=True)
    e.add_argument("--frames", type=int, default=400, help="frames in total")
    e.add_argument("--camera", default="front")
    e.add_argument("--seed", type=int, default=0)
    e.add_argument("--obb", action="store_true",
                   help="oriented boxes (episode version 2) for an OBB model")
    e.add_argument("--json", action="store_true")
    e.set_defaults(handler=_cmd_detector_export)
    t = dsub.add_parser("train", help="train YOLO11 offline; report held-out mAP")
    t.add_argument("--data", type=Path, required=True, help="data.yaml or its folder")
    t.add_argument("--out", type=Path, default=Path("runs/detector"))
    t.add_argument("--model", default="yolo11n.yaml",
                   help="model YAML (random init); for a dataset exported with --obb, its OBB "
                        "version (yolo11n.yaml -> yolo11n-obb.yaml)")
    t.add_argument("--weights", type=Path, default=None, help="local .pt to start from")
    t.add_argument("--epochs", type=int, default=25)
    t.add_argument("--imgsz", type=int, default=320)
    t.add_argument("--batch", type=int, default=16)
    t.add_argument("--device", default="cpu")
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--json", action="store_true")
    t.set_defaults(handler=_cmd_detector_train)
    lb = dsub.add_parser("label", help="write detector boxes into every episode")
    lb.add_argument("dir", type=Path)
    lb.add_argument("--weights", type=Path, required=True)
    lb.add_argument("--camera", default="front")
    lb.add_argument("--batch", type=int, default=16)
    lb.add_argument("--device", default="cpu")
    lb.add_argument("--json", action="store_true")
    lb.set_defaults(handler=_cmd_detector_label)
    ui = dsub.add_parser("label-ui", help="label grasp boxes by hand in the browser")
    ui.add_argument("dirs", type=Path, nargs="+")
    ui.add_argument("--out", type=Path, required=True, help="YOLO dataset folder")
    ui.add_argument("--frames", type=int, default=500)
    ui.add_argument("--camera", default="front")
    ui.add_argument("--port", type=int, default=8090)
    ui.add_argument("--classes", default=None,
                    help="comma-separated class names (default: the tasks' targets)")
    ui.add_argument("--obb", action="store_true",
                    help="oriented boxes: turn a box with [ and ] (Shift: finer); labels as "
                         "four corners, for an OBB model (as `export --obb`)")
    ui.set_defaults(handler=_cmd_detector_label_ui)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="robograsp", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("collect", help="record scripted expert demonstrations in the twin")
    p.add_argument("--task", required=True, choices=list(TASK_NAMES))
    p.add_argument("--episodes", type=int, default=10)
    p.add_argument("--out", type=Path, default=Path("recordings"))
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--target", default=None, help="one target (default: all, round-robin)")
    p.add_argument("--placement", type=int, default=None, help="one placement index")
    p.add_argument("--robot", default="rg6", help="built-in robot name or robot spec YAML")
    p.add_argument("--fps", type=float, default=10.0, help="control/recording rate [Hz]")
    p.add_argument("--width", type=int, default=320)
    p.add_argument("--height", type=int, default=240)
    p.add_argument("--no-record", action="store_true",
                   help="only score the expert; write nothing (no rendering, fast)")
    p.add_argument("--json", action="store_true", help="print a final JSON summary line")
    p.set_defaults(handler=_cmd_collect)

    d = sub.add_parser("dataset", help="check, summarise, curate, export or import episodes")
    dsub = d.add_subparsers(dest="dataset_command", required=True)
    c = dsub.add_parser("check", help="validate every episode; exit 1 if any is bad")
    c.add_argument("dir", type=Path)
    c.add_argument("--no-images", action="store_true", help="skip decoding every frame")
    c.add_argument("--json", action="store_true")
    c.set_defaults(handler=_cmd_dataset_check)
    i = dsub.add_parser("info", help="episodes, frames, tasks, targets, success rate")
    i.add_argument("dir", type=Path)
    i.add_argument("--json", action="store_true")
    i.set_defaults(handler=_cmd_dataset_info)
    x = dsub.add_parser("export", help="episodes -> a LeRobot v3 dataset or a robomimic file "
                                       "(docs/datasets.md; YOLO: `detector export`)")
    x.add_argument("dir", type=Path)
    x.add_argument("--format", required=True, choices=["lerobot", "robomimic"])
    x.add_argument("--out", type=Path, required=True,
                   help="lerobot: a new folder; robomimic: a new .hdf5 file")
    x.add_argument("--repo-id", default=None,
                   help="lerobot only: dataset name, owner/name (default robograsp/<out name>)")
    x.add_argument("--codec", default=None, choices=["h264", "av1"],
                   help="lerobot only: video codec (default h264, yuv420p)")
    x.add_argument("--fps", type=float, default=None,
                   help="exported rate [Hz], dividing the recorded one (default: recorded)")
    x.add_argument("--json", action="store_true")
    x.set_defaults(handler=_cmd_dataset_export)
    im = dsub.add_parser("import", help="a local LeRobot v3 dataset -> episodes "
                                        "(docs/datasets.md, Import)")
    im.add_argument("src", type=Path, help="the LeRobot dataset folder (meta/info.json)")
    im.add_argument("--format", required=True, choices=["lerobot"])
    im.add_argument("--out", type=Path, required=True, help="a new folder for the episodes")
    im.add_argument("--json", action="store_true")
    im.set_defaults(handler=_cmd_dataset_import)
    add_curation_commands(dsub)
    _add_detector(sub)
    add_node_commands(sub)
    add_policy_commands(sub)
    add_eval_commands(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    handler: Handler = args.handler
    try:
        return handler(args)
    except RoboGraspError as exc:
        print(f"robograsp: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("robograsp: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
