"""`robograsp eval`: N seeded closed-loop rollouts of a checkpoint in the twin.

Placements are a function of (split, seed, rollout index) only, drawn from placement
streams that no demonstration source uses (robograsp/tasks/seeding.py): every model
evaluated with the same --seed meets the same object positions (the paper's testing
standardisation), and none of them is a demonstration's. `--placements seen` (the default)
puts the paper's layouts down with fresh jitter; `--placements held-out` shifts them into
regions no demo used (TaskSpec.held_out). Each rollout gets a fresh twin;
a rollout that raises is reported with its error and counted as a failure, and the run
goes on. Every rate carries its Wilson 95 % interval (evaluation/stats.py).
"""

from __future__ import annotations

import json
import sys
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from robograsp.control.ik import IKController
from robograsp.detection.detector import GraspDetector
from robograsp.errors import ConfigError
from robograsp.evaluation.rollout import RolloutResult, run_rollout
from robograsp.evaluation.stats import wilson
from robograsp.evaluation.video import annotate, write_video
from robograsp.policies.policy import Policy
from robograsp.sim.robot_spec import load_robot_spec
from robograsp.sim.scene import SceneConfig
from robograsp.sim.twin import Twin
from robograsp.tasks.registry import get_task
from robograsp.tasks.seeding import DEFAULT_EVAL_SEED as DEFAULT_SEED
from robograsp.tasks.seeding import draw_scene
from robograsp.tasks.spec import PLACEMENT_SPLITS, Placement


@dataclass(frozen=True)
class EvalConfig:
    checkpoint: Path
    task: str
    episodes: int = 10
    target: str | None = None
    detector: Path | None = None
    seed: int = DEFAULT_SEED
    video_dir: Path | None = None
    max_seconds: float = 15.0
    robot: str = "rg6"
    device: str = "cpu"
    inference_steps: int | None = None  # DDIM steps at act() (default: the checkpoint's)
    action_steps: int | None = None  # actions executed per chunk (default: the checkpoint's)
    gripper: str = "latch"  # the run-time gripper rule (robograsp/actions.py), or "raw"
    box_guidance: float = 1.0  # classifier-free guidance on the box (Policy); 1 = none
    placements: str = "seen"  # PLACEMENT_SPLITS
    scene: SceneConfig = field(default_factory=SceneConfig)

    def __post_init__(self) -> None:
        if self.episodes < 1:
            raise ConfigError(f"--episodes must be >= 1, got {self.episodes}")
        if self.placements not in PLACEMENT_SPLITS:
            raise ConfigError(f"--placements {self.placements!r}: expected one of "
                              f"{list(PLACEMENT_SPLITS)}")
        task = get_task(self.task)
        if self.target is not None:
            task.target(self.target)


@dataclass
class TargetReport:
    episodes: int = 0
    successes: int = 0
    grasp_attempts: int = 0
    grasp_successes: int = 0
    errors: int = 0
    durations: list[float] = field(default_factory=list)
    detections: int = 0  # control steps where the detector gave a box (detector source)
    steps: int = 0
    wrong_object: int = 0  # rollouts that lifted an object other than the target

    @property
    def tsr(self) -> float:
        return 100.0 * self.successes / self.episodes if self.episodes else 0.0

    @property
    def gsr(self) -> float:
        """Successful grasps / grasp attempts, in percent (the paper's definition)."""
        return 100.0 * self.grasp_successes / self.grasp_attempts if self.grasp_attempts \
            else 0.0

    @property
    def tsr_ci95(self) -> tuple[float, float]:
        """Wilson 95 % interval of the TSR, in percent."""
        low, high = wilson(self.successes, self.episodes)
        return 100.0 * low, 100.0 * high

    def to_json(self) -> dict[str, Any]:
        return {"tsr": self.tsr, "tsr_ci95": list(self.tsr_ci95), "gsr": self.gsr,
                "episodes": self.episodes, "successes": self.successes,
                "attempts": self.grasp_attempts, "grasp_successes": self.grasp_successes,
                "errors": self.errors, "detection_rate":
                    self.detections / self.steps if self.steps else None,
                "wrong_object_lifts": self.wrong_object,
                "mean_time_s": float(np.mean(self.durations)) if self.durations else 0.0}


@dataclass
class EvalResult:
    checkpoint: str
    policy: str
    task: str
    seed: int
    box_source: str
    per_target: dict[str, TargetReport] = field(default_factory=dict)
    rollouts: list[dict] = field(default_factory=list)
    wall_s: float = 0.0
    placements: str = "seen"
    gripper: str = "latch"  # the run-time gripper rule the rollouts executed
    box_guidance: float = 1.0  # classifier-free guidance on the box the rollouts sampled with

    def total(self) -> TargetReport:
        t = TargetReport()
        for r in self.per_target.values():
            t.episodes += r.episodes
            t.successes += r.successes
            t.grasp_attempts += r.grasp_attempts
            t.grasp_successes += r.grasp_successes
            t.errors += r.errors
            t.durations += r.durations
            t.detections += r.detections
            t.steps += r.steps
            t.wrong_object += r.wrong_object
        return t

    def to_json(self) -> dict:
        total = self.total()
        return {"checkpoint": self.checkpoint, "policy": self.policy, "task": self.task,
                "seed": self.seed, "placements": self.placements,
                "box_source": self.box_source, "gripper": self.gripper,
                "box_guidance": self.box_guidance, "tsr": total.tsr,
                "gsr": total.gsr, "episodes": total.episodes, "errors": total.errors,
                "per_target": {k: v.to_json() for k, v in self.per_target.items()},
                "rollouts": self.rollouts, "wall_s": self.wall_s}


def schedule(task_name: str, target: str | None, seed: int, i: int,
             placements: str = "seen") -> tuple[str, Placement]:
    """Rollout i's target and placement: targets round-robin; for `seen`, the target's
    layouts in turn with fresh jitter, for `held-out` a layout drawn and shifted into a
    region no demo used. Each split has its own stream, so the two never share draws."""
    if placements not in ("seen", "held-out"):
        raise ConfigError(f"placements {placements!r}: expected one of {list(PLACEMENT_SPLITS)}")
    draw = draw_scene(get_task(task_name), "eval" if placements == "seen" else "held-out",
                      seed, i, target)
    return draw.target, draw.placement


def evaluate(cfg: EvalConfig, progress: bool | None = None,
             policy: Policy | None = None, detector: GraspDetector | None = None
             ) -> EvalResult:
    t0 = time.perf_counter()
    policy = policy or Policy.load(cfg.checkpoint, device=cfg.device,
                                   num_inference_steps=cfg.inference_steps,
                                   action_steps=cfg.action_steps, gripper=cfg.gripper,
                                   box_guidance=cfg.box_guidance)
    task = get_task(cfg.task)
    if tuple(policy.action_layout) != task.action_layout:
        raise ConfigError(f"{cfg.checkpoint}: action layout {list(policy.action_layout)}; "
                          f"task {task.name} is executed as {list(task.action_layout)}")
    if detector is None and cfg.detector is not None and policy.config.use_grasp_box \
            and not task.prompted:
        detector = GraspDetector(cfg.detector, device=cfg.device)
    if detector is not None and policy.config.box_angle and not detector.oriented:
        raise ConfigError(f"{cfg.checkpoint} reads the grasp box's angle; --detector "
                          f"{cfg.detector} predicts axis-aligned boxes (train one on "
                          "`detector export --obb`)")
    if detector is not None:
        unknown = [t for t in ([cfg.target] if cfg.target else task.target_names)
                   if t not in detector.names]
        if unknown:
            raise ConfigError(f"--detector {cfg.detector}: its classes {list(detector.names)} "
                              f"lack target(s) {unknown} of {task.name} (a detector trained "
                              "on another task?)")
    robot = load_robot_spec(cfg.robot)
    ik = IKController(robot)
    show = sys.stderr.isatty() if progress is None else progress
    result = EvalResult(str(cfg.checkpoint), policy.kind, task.name, cfg.seed, "",
                        placements=cfg.placements, gripper=getattr(policy, "gripper_mode", "raw"),
                        box_guidance=getattr(policy, "box_guidance", 1.0))
    bar = tqdm(range(cfg.episodes), desc=f"eval {policy.kind} {task.name}", unit="ep",
               disable=not show)
    for i in bar:
        name, placement = schedule(task.name, cfg.target, cfg.seed, i, cfg.placements)
        report = result.per_target.setdefault(name, TargetReport())
        report.episodes += 1
        record = {"index": i, "target": name, "placement": placement.index,
                  "split": placement.split,
                  "positions": {k: list(v) for k, v in placement.positions.items()}}
        if placement.yaws:  # turned objects (pick_cup_yaw): their headings [rad]
            record["yaws"] = {k: round(v, 5) for k, v in placement.yaws.items()}
        try:
            with Twin(robot, task, name, placement, cfg.scene) as twin:
                out: RolloutResult = run_rollout(
                    policy, twin, ik, fps=policy.fps, max_seconds=cfg.max_seconds,
                    detector=detector, seed=cfg.seed + i,
                    record_frames=cfg.video_dir is not None, on_frame=annotate)
            result.box_source = out.box_source
            report.successes += int(out.success)
            report.grasp_attempts += out.grasp_attempts
            report.grasp_successes += out.grasp_successes
            report.durations.append(out.duration_s)
            if out.box_source == "detector":
                report.detections += out.detections
                report.steps += out.steps
            report.wrong_object += int(out.wrong_object is not None)
            record.update(success=out.success, attempts=out.grasp_attempts,
                          grasp_successes=out.grasp_successes, time_s=out.duration_s,
                          detections=out.detections, steps=out.steps,
                          wrong_object=out.wrong_object, prompt=out.prompt)
            if cfg.video_dir is not None and out.frames:
                ok = "ok" if out.success else "fail"
                record["video"] = str(write_video(
                    cfg.video_dir / f"{task.name}_{name}_{i:03d}_{ok}.mp4", out.frames,
                    policy.fps))
        except Exception as exc:  # noqa: BLE001 - one bad rollout must not end the run
            report.errors += 1
            record.update(success=False, error=f"{type(exc).__name__}: {exc}",
                          traceback=traceback.format_exc(limit=5))
            print(f"robograsp eval: rollout {i} ({name}) failed: {exc}", file=sys.stderr)
        result.rollouts.append(record)
        total = result.total()
        bar.set_postfix(tsr=f"{total.tsr:.0f}%", gsr=f"{total.gsr:.0f}%")
    result.wall_s = time.perf_counter() - t0
    return result


def print_report(result: EvalResult) -> None:
    print(f"{result.policy} on {result.task} (box: {result.box_source or 'n/a'}, "
          f"{result.placements} placements, seed {result.seed})")
    print(f"{'target':<22}{'TSR %':>7}{'95% CI':>13}{'GSR %':>7}{'eps':>5}{'attempts':>9}"
          f"{'wrong obj':>10}{'boxes %':>8}{'time s':>8}")
    rows = list(result.per_target.items()) + [("all", result.total())]
    for name, r in rows:
        j = r.to_json()
        low, high = j["tsr_ci95"]
        boxes = f"{100 * j['detection_rate']:.0f}" if j["detection_rate"] is not None else "-"
        print(f"{name:<22}{j['tsr']:>7.1f}{f'{low:.0f}-{high:.0f}':>13}{j['gsr']:>7.1f}"
              f"{j['episodes']:>5}{j['attempts']:>9}{j['wrong_object_lifts']:>10}"
              f"{boxes:>8}{j['mean_time_s']:>8.1f}")


def dump_json(result: EvalResult, path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(result.to_json(), indent=2))
