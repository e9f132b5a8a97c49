"""Shared by the benchmarks: run sizes, timing statistics, markdown tables, machine info,
and the twin set-up and scripted-expert episode loop the twin benchmarks time along."""

from __future__ import annotations

import robograsp  # noqa: F401  (sets MUJOCO_GL before anything imports mujoco)

import dataclasses
import os
import platform
import sys
from collections.abc import Callable, Sequence
from datetime import datetime, timezone
from pathlib import Path

import h5py
import mujoco
import numpy as np

from robograsp.actions import Action
from robograsp.control.ik import IKController
from robograsp.episode import run_episode
from robograsp.experts.scripted import ScriptedExpert
from robograsp.sim.robot_spec import RobotSpec
from robograsp.sim.scene import SceneConfig
from robograsp.sim.twin import Twin
from robograsp.tasks.registry import get_task
from robograsp.tasks.seeding import draw_scene

HERE = Path(__file__).resolve().parent
RESOLUTIONS = ((320, 240), (640, 480))
RECORD_FPS = 30.0  # the rate "2 cameras x 30 fps" has to be sustained at
MB = 1e6  # bytes; "MB" below is 10^6 bytes
# Expert episodes per task: every target gets the same share (pick_cup: 5 x 10).
EXPERT_EPISODES = {"pick_big": 40, "pick_cup": 50, "pick_goods": 40}


@dataclasses.dataclass(frozen=True)
class Sizes:
    """How much work each benchmark does (full run or --quick)."""

    render_frames: int  # per camera and resolution
    record_steps: int  # per recording variant
    ik_periods: float  # circle periods tracked, per speed
    physics_idle_s: float  # simulated seconds of the idle scene
    physics_episodes: int  # expert episodes per pick_cup target
    collect_episodes: int  # recorded pick_cup episodes per resolution (end-to-end case)
    expert_episodes: dict[str, int]
    detector_frames: int = 300  # timed detect() calls per inference size
    detector_episodes: int = 5  # recorded pick_goods episodes to train and infer on
    policy_train_steps: int = 40  # timed optimiser steps of the cpu preset (paper: 1/5)
    policy_act_calls: int = 30  # timed Policy.act() calls per preset
    policy_threads: tuple[int, ...] = ()  # torch threads to time; () = 1 and all cores


FULL = Sizes(200, 300, 3.0, 10.0, 2, 5, EXPERT_EPISODES, 300, 5)
QUICK = Sizes(50, 60, 1.0, 2.0, 1, 1, {"pick_big": 5, "pick_cup": 5, "pick_goods": 5}, 30, 5,
              10, 5)

BenchResult = tuple[dict[str, object], str]  # raw numbers for results.json, markdown


# --- statistics and output ----------------------------------------------------------------
def stats_ms(seconds: Sequence[float]) -> dict[str, float]:
    """Summary of durations [s] in milliseconds."""
    a = np.asarray(seconds, dtype=np.float64) * 1e3
    return {"n": int(a.size), "p50": float(np.percentile(a, 50)),
            "p99": float(np.percentile(a, 99)), "mean": float(a.mean()),
            "min": float(a.min()), "max": float(a.max())}


def table(headers: Sequence[str], rows: Sequence[Sequence[object]]) -> str:
    def cell(v: object) -> str:
        return f"{v:.2f}" if isinstance(v, float) else str(v)

    lines = ["| " + " | ".join(headers) + " |",
             "|" + "|".join("---" if i == 0 else "---:" for i in range(len(headers))) + "|"]
    lines += ["| " + " | ".join(cell(v) for v in row) + " |" for row in rows]
    return "\n".join(lines)


def log(msg: str) -> None:
    print(f"[bench] {msg}", file=sys.stderr, flush=True)


# --- machine ------------------------------------------------------------------------------
def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def _cv2_version() -> str:
    import cv2

    return str(cv2.__version__)


def machine_info() -> dict[str, object]:
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:
        cores = os.cpu_count() or 0
    return {
        "date_utc": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "platform": platform.platform(), "cpu": _cpu_model(), "cores": cores,
        "python": platform.python_version(), "mujoco": mujoco.__version__,
        "numpy": np.__version__, "h5py": h5py.__version__,
        "hdf5": h5py.version.hdf5_version, "opencv": _cv2_version(),
        "MUJOCO_GL": os.environ.get("MUJOCO_GL", ""),
    }


def gl_renderer() -> str:
    """GL_RENDERER of the current context (call right after a render)."""
    try:
        from OpenGL import GL

        raw = GL.glGetString(GL.GL_RENDERER)
        return raw.decode() if isinstance(raw, bytes) else str(raw)
    except Exception as exc:  # noqa: BLE001  (informational only)
        return f"unknown ({type(exc).__name__})"


# --- twin ---------------------------------------------------------------------------------
def make_twin(robot: RobotSpec, task_name: str, target: str, seed: int,
              scene: SceneConfig | None = None, placement_index: int = 0) -> Twin:
    task = get_task(task_name)
    placement = draw_scene(task, "demo", seed, 0, target, placement_index).placement
    return Twin(robot, task, target, placement, scene)


def run_expert_episode(twin: Twin, ik: IKController, rng: np.random.Generator, fps: float,
                       on_step: Callable[[int], None] | None = None,
                       max_seconds: float = 15.0, settle_seconds: float = 0.3) -> bool:
    """One scripted-expert episode stepped as robograsp.collect does.

    `on_step(i)` runs at the start of control step i, where collect observes and records.
    Returns task success.
    """
    dt = 1.0 / fps
    expert = ScriptedExpert(twin, twin.target, rng, twin.ee_pose().pos)

    def act(i: int) -> Action:
        if on_step is not None:
            on_step(i)
        return expert.act(dt)

    return run_episode(twin, ik, act, fps=fps, max_seconds=max_seconds,
                       settle_seconds=settle_seconds).success
