"""`robograsp collect`: scripted expert demonstrations in the twin, one HDF5 file each."""

from __future__ import annotations

import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from tqdm import tqdm

from robograsp.actions import Action
from robograsp.control.ik import IKController
from robograsp.data.meta import CameraInfo, EpisodeMeta
from robograsp.data.writer import EpisodeWriter
from robograsp.episode import run_episode
from robograsp.errors import ConfigError
from robograsp.experts.scripted import ScriptedExpert
from robograsp.prompt import draw_like_an_operator
from robograsp.sim.observe import observe
from robograsp.sim.robot_spec import load_robot_spec
from robograsp.sim.scene import SceneConfig
from robograsp.sim.twin import Twin
from robograsp.tasks.registry import get_task
from robograsp.tasks.seeding import draw_scene
from robograsp.tasks.spec import Placement, TaskSpec


@dataclass(frozen=True)
class CollectConfig:
    """Options of `robograsp collect`.

    target: one target, or None to cycle through the task's targets.
    fps: control and recording rate [Hz].
    max_seconds: episode time limit [s].
    settle_seconds: recording continues this long after success is reached [s].
    record: write episodes (False only scores the expert, much faster: no rendering).
    """

    task: str
    episodes: int
    out: Path = Path("recordings")
    seed: int = 0
    target: str | None = None
    placement: int | None = None
    robot: str = "rg6"
    fps: float = 10.0
    max_seconds: float = 15.0
    settle_seconds: float = 0.3
    record: bool = True
    scene: SceneConfig = field(default_factory=SceneConfig)

    def __post_init__(self) -> None:
        if self.episodes < 1:
            raise ConfigError(f"--episodes must be >= 1, got {self.episodes}")
        if not 1.0 <= self.fps <= 60.0:
            raise ConfigError(f"--fps must be in 1..60 Hz, got {self.fps}")
        task = get_task(self.task)
        if self.target is not None:
            task.target(self.target)


@dataclass
class TargetStats:
    episodes: int = 0
    successes: int = 0
    grasp_attempts: int = 0
    grasp_successes: int = 0


@dataclass
class CollectResult:
    task: str
    episodes: int = 0
    successes: int = 0
    paths: list[Path] = field(default_factory=list)
    per_target: dict[str, TargetStats] = field(default_factory=dict)

    def to_json(self) -> dict[str, object]:
        return {
            "task": self.task, "episodes": self.episodes, "successes": self.successes,
            "success_rate": self.successes / self.episodes if self.episodes else 0.0,
            "files": [str(p) for p in self.paths],
            "per_target": {k: vars(v) for k, v in self.per_target.items()},
        }


def demo_scene(task: TaskSpec, target: str | None, seed: int, i: int,
               placement: int | None = None) -> tuple[str, Placement, np.random.Generator]:
    """Demo i's target, placement and generator (the expert's variation draws on after the
    placement), from the `demo` stream: never an evaluation scene (tasks/seeding.py)."""
    draw = draw_scene(task, "demo", seed, i, target, placement)
    return draw.target, draw.placement, draw.rng


def collect(cfg: CollectConfig, progress: bool | None = None) -> CollectResult:
    """Run cfg.episodes expert demonstrations; returns what was saved and how it went."""
    task = get_task(cfg.task)
    robot = load_robot_spec(cfg.robot)
    ik = IKController(robot)
    result = CollectResult(task=task.name)
    twins: dict[str, Twin] = {}
    show = sys.stderr.isatty() if progress is None else progress
    bar = tqdm(range(cfg.episodes), desc=f"collect {task.name}", unit="ep", disable=not show)
    try:
        for i in bar:
            target, placement, rng = demo_scene(task, cfg.target, cfg.seed, i, cfg.placement)
            if target not in twins:
                twins[target] = Twin(robot, task, target, placement, cfg.scene)
            twin = twins[target]
            twin.reset(placement)
            ok, attempts, grasps, path = _run_episode(cfg, task, twin, ik, rng, placement.index)
            stats = result.per_target.setdefault(target, TargetStats())
            stats.episodes += 1
            stats.successes += int(ok)
            stats.grasp_attempts += attempts
            stats.grasp_successes += grasps
            result.episodes += 1
            result.successes += int(ok)
            if path is not None:
                result.paths.append(path)
            bar.set_postfix(success=f"{result.successes}/{result.episodes}")
    finally:
        for twin in twins.values():
            twin.close()
    return result


def _run_episode(cfg: CollectConfig, task: TaskSpec, twin: Twin, ik: IKController,
                 rng: np.random.Generator, placement: int
                 ) -> tuple[bool, int, int, Path | None]:
    dt = 1.0 / cfg.fps
    expert = ScriptedExpert(twin, twin.target, rng, twin.ee_pose().pos)
    writer = _open_writer(cfg, task, twin, placement, rng) if cfg.record else None

    def act(_step: int) -> Action:
        obs = observe(twin, render=cfg.record)  # what the cameras see before the action
        action = expert.act(dt)
        if writer is not None:
            writer.add_step(**obs.as_step(), action=action.vector(task.action_layout))
        return action

    try:
        out = run_episode(twin, ik, act, fps=cfg.fps, max_seconds=cfg.max_seconds,
                          settle_seconds=cfg.settle_seconds)
        path = None
        if writer is not None:
            path = writer.save(out.success, {"grasp_attempts": out.grasp_attempts,
                                             "grasp_successes": out.grasp_successes})
        return out.success, out.grasp_attempts, out.grasp_successes, path
    except BaseException:
        if writer is not None:
            writer.discard()
        raise


def _open_writer(cfg: CollectConfig, task: TaskSpec, twin: Twin, placement: int,
                 rng: np.random.Generator) -> EpisodeWriter:
    # A prompted task's demo is prompted as the app's operator prompts: a box dragged around
    # the target, loose and off-centre (drawn after the expert planned, so the plan is the
    # same as without it).
    prompt = draw_like_an_operator(
        twin.grasp_box(twin.target), task.class_names.index(twin.target),
        cfg.scene.image_width, cfg.scene.image_height, rng).grasp_box() \
        if task.prompted else None
    meta = EpisodeMeta(
        task=task.name, target=twin.target, robot=twin.robot.name, source="expert",
        fps=cfg.fps, class_names=task.class_names, action_layout=task.action_layout,
        joint_names=twin.robot.arm_joints, object_names=twin.objects, prompt_box=prompt,
        seed=cfg.seed, placement=placement,
    )
    cameras = {c: CameraInfo(c, cfg.scene.image_width, cfg.scene.image_height,
                             twin.intrinsics(c)) for c in twin.cameras}
    return EpisodeWriter(cfg.out, meta, cameras, obbs=True)
