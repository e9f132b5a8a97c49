"""`make bench`: rendering, recording, IK, physics and scripted-expert benchmarks.

    python -m benchmarks.run [--quick] [--only render,record,ik,physics,expert]

Prints one markdown table per benchmark and writes the raw numbers to
benchmarks/results.json (benchmarks/results_quick.json with --quick, so a quick check never
overwrites the figures docs/benchmarks.md quotes). A full run takes a few minutes on two CPU
cores; --quick takes well under one.

Benchmarks:
  render   ms per Twin.render frame, front and wrist, 320x240 and 640x480, along expert runs.
  record   EpisodeWriter.add_step with two 640x480 cameras (JPEG-in-HDF5), on rendered twin
           frames plus mild sensor noise and on pure random noise (worst case), against raw
           uint8 HDF5 frames (lzf, gzip-1, uncompressed) written directly with h5py; and
           collect(record=True) end to end (twin rendering + recording) at 30 fps.
  ik       IKController.step at 100 Hz while tracking a target moving on a circle, driving
           the twin's arm: step time, IK error and the simulated arm's tracking error.
  physics  ms of CPU per simulated second of the pick_cup scenes, no rendering.
  expert   robograsp.collect.collect(record=False): TSR and GSR per task and target.
"""

from __future__ import annotations

import robograsp  # noqa: F401  (sets MUJOCO_GL before anything imports mujoco)

import argparse
import dataclasses
import json
import os
import platform
import shutil
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from datetime import datetime, timezone
from pathlib import Path

import h5py
import mujoco
import numpy as np

from robograsp.collect import ACTION_LAYOUT, CollectConfig, collect
from robograsp.control.ee_controller import TOP_DOWN, EEController
from robograsp.control.ik import IKController
from robograsp.data.meta import CameraInfo, EpisodeMeta
from robograsp.data.reader import EpisodeReader
from robograsp.data.writer import EpisodeWriter
from robograsp.experts.scripted import ScriptedExpert
from robograsp.geometry import Pose, rotation_angle
from robograsp.sim.observe import Observation, observe
from robograsp.sim.robot_spec import RobotSpec, load_robot_spec
from robograsp.sim.scene import SceneConfig
from robograsp.sim.twin import Twin
from robograsp.tasks.metrics import SuccessMonitor
from robograsp.tasks.registry import get_task

HERE = Path(__file__).resolve().parent
BENCHMARKS = ("render", "record", "ik", "physics", "expert")
RESOLUTIONS = ((320, 240), (640, 480))
RECORD_FPS = 30.0  # the rate "2 cameras x 30 fps" has to be sustained at
NOISE_SIGMA = 3.0  # [grey levels] Gaussian sensor noise added to rendered frames
# Expert episodes per task: every target gets the same share (pick_cup: 5 x 10).
EXPERT_EPISODES = {"pick_big": 40, "pick_cup": 50, "pick_goods": 40}
REQUIRED_SUCCESS = 0.95
REQUIRED_EPISODES = 40
MB = 1e6  # bytes; "MB" below is 10^6 bytes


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


FULL = Sizes(200, 300, 3.0, 10.0, 2, 5, EXPERT_EPISODES)
QUICK = Sizes(50, 60, 1.0, 2.0, 1, 1, {"pick_big": 5, "pick_cup": 5, "pick_goods": 5})


# --- small helpers ------------------------------------------------------------------------
def _stats_ms(seconds: Sequence[float]) -> dict[str, float]:
    """Summary of durations [s] in milliseconds."""
    a = np.asarray(seconds, dtype=np.float64) * 1e3
    return {"n": int(a.size), "p50": float(np.percentile(a, 50)),
            "p99": float(np.percentile(a, 99)), "mean": float(a.mean()),
            "min": float(a.min()), "max": float(a.max())}


def _table(headers: Sequence[str], rows: Sequence[Sequence[object]]) -> str:
    def cell(v: object) -> str:
        return f"{v:.2f}" if isinstance(v, float) else str(v)

    lines = ["| " + " | ".join(headers) + " |",
             "|" + "|".join("---" if i == 0 else "---:" for i in range(len(headers))) + "|"]
    lines += ["| " + " | ".join(cell(v) for v in row) + " |" for row in rows]
    return "\n".join(lines)


def _log(msg: str) -> None:
    print(f"[bench] {msg}", file=sys.stderr, flush=True)


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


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


def _cv2_version() -> str:
    import cv2

    return str(cv2.__version__)


def _gl_renderer() -> str:
    """GL_RENDERER of the current context (call right after a render)."""
    try:
        from OpenGL import GL

        raw = GL.glGetString(GL.GL_RENDERER)
        return raw.decode() if isinstance(raw, bytes) else str(raw)
    except Exception as exc:  # noqa: BLE001  (informational only)
        return f"unknown ({type(exc).__name__})"


def _make_twin(robot: RobotSpec, task_name: str, target: str, seed: int,
               scene: SceneConfig | None = None, placement_index: int = 0) -> Twin:
    task = get_task(task_name)
    placement = task.placement(target, placement_index, np.random.default_rng(seed))
    return Twin(robot, task, target, placement, scene)


def run_expert_episode(twin: Twin, ik: IKController, rng: np.random.Generator, fps: float,
                       on_step: Callable[[int], None] | None = None,
                       max_seconds: float = 15.0, settle_seconds: float = 0.3) -> bool:
    """One scripted-expert episode stepped as robograsp.collect does.

    `on_step(i)` runs at the start of control step i, where collect observes and records.
    Returns task success.
    """
    dt = 1.0 / fps
    controller = EEController(twin, ik)
    expert = ScriptedExpert(twin, twin.target, rng, twin.ee_pose().pos)
    success = SuccessMonitor(twin, twin.target)
    done_at: float | None = None
    i = 0
    while twin.time < max_seconds:
        if on_step is not None:
            on_step(i)
        position, gripper = expert.act(dt)
        controller.run(position, gripper, dt, lambda _g: success.update())
        i += 1
        if success.success and done_at is None:
            done_at = twin.time
        if done_at is not None and twin.time - done_at >= settle_seconds:
            break
    return success.success


# --- a. rendering -------------------------------------------------------------------------
def _render_variants() -> list[tuple[int, int, dict[str, int]]]:
    """(width, height, extra SceneConfig fields): both sizes with the scene's defaults, and
    with 4x multisampling where SceneConfig offers it (for comparison)."""
    out: list[tuple[int, int, dict[str, int]]] = [(w, h, {}) for w, h in RESOLUTIONS]
    if "msaa_samples" in {f.name for f in dataclasses.fields(SceneConfig)}:
        default = SceneConfig().msaa_samples  # type: ignore[attr-defined]
        if default != 4:
            out += [(w, h, {"msaa_samples": 4}) for w, h in RESOLUTIONS]
    return out


def bench_render(robot: RobotSpec, sizes: Sizes) -> tuple[dict[str, object], str]:
    ik = IKController(robot)
    default_msaa = getattr(SceneConfig(), "msaa_samples", None)
    results: dict[str, object] = {"scene": "pick_cup / grey_mug", "frames_per_camera":
                                  sizes.render_frames, "default_msaa_samples": default_msaa}
    cases: list[dict[str, object]] = []
    results["cases"] = cases
    rows = []
    for width, height, extra in _render_variants():
        msaa = extra.get("msaa_samples", default_msaa)
        twin = _make_twin(robot, "pick_cup", "grey_mug", 0,
                          SceneConfig(image_width=width, image_height=height, **extra))
        try:
            times: dict[str, list[float]] = {c: [] for c in twin.cameras}
            first: dict[str, float] = {}
            for cam in twin.cameras:  # the first call creates the GL context and renderer
                t0 = time.perf_counter()
                twin.render(cam)
                first[cam] = time.perf_counter() - t0
            results.setdefault("gl_renderer", _gl_renderer())

            def on_step(_i: int) -> None:
                for cam in twin.cameras:  # front, wrist alternate, as when recording
                    if len(times[cam]) < sizes.render_frames:
                        t0 = time.perf_counter()
                        twin.render(cam)
                        times[cam].append(time.perf_counter() - t0)

            episode = 0
            while min(len(v) for v in times.values()) < sizes.render_frames:
                twin.reset(get_task("pick_cup").placement(
                    "grey_mug", episode % 4, np.random.default_rng([0, episode])))
                run_expert_episode(twin, ik, np.random.default_rng([1, episode]), 10.0,
                                   on_step)
                episode += 1
        finally:
            twin.close()
        for cam in times:
            s = _stats_ms(times[cam])
            cases.append({"camera": cam, "width": width, "height": height,
                          "msaa_samples": msaa, "scene_default": not extra,
                          "first_frame_ms": first[cam] * 1e3, **s})
            rows.append((cam, f"{width}x{height}",
                         f"{msaa}" + (" (default)" if not extra else ""), s["n"], s["p50"],
                         s["p99"], s["mean"], first[cam] * 1e3, 1e3 / s["mean"]))
    md = ("### Rendering (Twin.render, pick_cup scene, frames along expert episodes)\n\n"
          f"GL renderer: {results.get('gl_renderer')}\n\n"
          + _table(("camera", "size", "MSAA", "frames", "p50 ms", "p99 ms", "mean ms",
                    "first frame ms", "frames/s"), rows))
    return results, md


# --- b. recording -------------------------------------------------------------------------
def _frame_pool(robot: RobotSpec, width: int, height: int
                ) -> tuple[list[Observation], dict[str, list[np.ndarray]], Twin]:
    """Observations and rendered frames at every control step of one expert episode."""
    twin = _make_twin(robot, "pick_cup", "grey_mug", 0,
                      SceneConfig(image_width=width, image_height=height))
    ik = IKController(robot)
    observations: list[Observation] = []
    run_expert_episode(twin, ik, np.random.default_rng([1, 0]), 10.0,
                       lambda _i: observations.append(observe(twin, render=True)))
    frames = {c: [o.images[c] for o in observations] for c in twin.cameras}
    return observations, frames, twin


def _noisy(frames: list[np.ndarray], rng: np.random.Generator) -> list[np.ndarray]:
    out = []
    for f in frames:
        noise = rng.normal(0.0, NOISE_SIGMA, f.shape).round().astype(np.int16)
        out.append(np.clip(f.astype(np.int16) + noise, 0, 255).astype(np.uint8))
    return out


def _fsync(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _record_jpeg(out_dir: Path, twin: Twin, observations: list[Observation],
                 frames: dict[str, list[np.ndarray]], n_steps: int) -> dict[str, object]:
    task = twin.task
    meta = EpisodeMeta(
        task=task.name, target=twin.target, robot=twin.robot.name, source="expert",
        fps=RECORD_FPS, class_names=task.class_names, action_layout=ACTION_LAYOUT,
        joint_names=twin.robot.arm_joints, object_names=twin.objects, seed=0, placement=0)
    cams = {c: CameraInfo(c, twin.config.image_width, twin.config.image_height,
                          twin.intrinsics(c)) for c in twin.cameras}
    times = []
    start = time.perf_counter()
    writer = EpisodeWriter(out_dir, meta, cams)
    for i in range(n_steps):
        o = observations[i % len(observations)]
        step = o.as_step()
        step["images"] = {c: frames[c][i % len(frames[c])] for c in cams}
        step["timestamp"] = i / RECORD_FPS
        action = np.array([*o.ee_pose[:3], o.gripper])
        t0 = time.perf_counter()
        writer.add_step(**step, action=action)  # type: ignore[arg-type]
        times.append(time.perf_counter() - t0)
    t0 = time.perf_counter()
    path = writer.save(True)
    save_s = time.perf_counter() - t0
    total_s = time.perf_counter() - start
    size = path.stat().st_size
    with EpisodeReader(path) as reader:
        jpeg_bytes = [reader.encoded_image(c, t).size for c in cams for t in range(n_steps)]
        t0 = time.perf_counter()
        for c in cams:
            for t in range(n_steps):
                reader.image(c, t)
        read_s = time.perf_counter() - t0
    path.unlink()
    return _record_result(n_steps, len(cams), times, save_s, total_s, size, read_s,
                          mean_frame_bytes=float(np.mean(jpeg_bytes)))


def _record_raw(out_dir: Path, frames: dict[str, list[np.ndarray]], n_steps: int,
                compression: str | None, opts: int | None) -> dict[str, object]:
    path = out_dir / f"raw_{compression or 'none'}.hdf5"
    cams = list(frames)
    h, w, _ = frames[cams[0]][0].shape
    times = []
    start = time.perf_counter()
    f = h5py.File(path, "w")
    ds = {c: f.create_dataset(f"images/{c}", shape=(0, h, w, 3), maxshape=(None, h, w, 3),
                              dtype=np.uint8, chunks=(1, h, w, 3), compression=compression,
                              compression_opts=opts) for c in cams}
    for i in range(n_steps):
        t0 = time.perf_counter()
        for c in cams:
            ds[c].resize(i + 1, axis=0)
            ds[c][i] = frames[c][i % len(frames[c])]
        times.append(time.perf_counter() - t0)
    t0 = time.perf_counter()
    f.close()
    _fsync(path)
    save_s = time.perf_counter() - t0
    total_s = time.perf_counter() - start
    size = path.stat().st_size
    with h5py.File(path, "r") as f:
        t0 = time.perf_counter()
        for c in cams:
            d = f[f"images/{c}"]
            for t in range(n_steps):
                d[t]
        read_s = time.perf_counter() - t0
    path.unlink()
    return _record_result(n_steps, len(cams), times, save_s, total_s, size, read_s)


def _record_result(n_steps: int, n_cams: int, step_times: list[float], save_s: float,
                   total_s: float, size: int, read_s: float,
                   mean_frame_bytes: float | None = None) -> dict[str, object]:
    n_frames = n_steps * n_cams
    steps_per_s = n_steps / total_s
    s = _stats_ms(step_times)
    return {
        "steps": n_steps, "frames": n_frames, "step_ms": s, "save_s": save_s,
        "total_s": total_s, "steps_per_s": steps_per_s, "frames_per_s": steps_per_s * n_cams,
        "file_bytes": size, "mb_per_frame": size / n_frames / MB,
        "mb_per_s_at_30fps": size / n_frames / MB * n_cams * RECORD_FPS,
        "mean_frame_bytes": mean_frame_bytes,
        "read_ms_per_frame": read_s / n_frames * 1e3,
        "sustains_2x30fps": bool(steps_per_s >= RECORD_FPS),
        "p99_within_30fps_period": bool(s["p99"] <= 1e3 / RECORD_FPS),
    }


def bench_record(robot: RobotSpec, sizes: Sizes, tmp_root: Path | None
                 ) -> tuple[dict[str, object], str]:
    width, height = 640, 480
    observations, clean, twin = _frame_pool(robot, width, height)
    rng = np.random.default_rng(0)
    try:
        pools = {
            "rendered+noise": {c: _noisy(v, rng) for c, v in clean.items()},
            "random noise": {c: [rng.integers(0, 256, (height, width, 3), dtype=np.uint8)
                                 for _ in range(8)] for c in clean},
        }
        del clean
        variants: list[tuple[str, str | None, int | None]] = [
            ("JPEG-in-HDF5 (EpisodeWriter)", "jpeg", None),
            ("raw uint8, lzf", "lzf", None),
            ("raw uint8, gzip-1", "gzip", 1),
            ("raw uint8, uncompressed", None, None),
        ]
        results: dict[str, object] = {
            "width": width, "height": height, "cameras": list(twin.cameras),
            "noise_sigma": NOISE_SIGMA, "pool_steps": len(observations),
            "target_fps": RECORD_FPS}
        cases: list[dict[str, object]] = []
        results["cases"] = cases
        rows = []
        out_dir = Path(tempfile.mkdtemp(prefix="robograsp_bench_", dir=tmp_root))
        try:
            for content, frames in pools.items():
                for label, kind, opts in variants:
                    _log(f"record: {label} / {content}")
                    if kind == "jpeg":
                        r = _record_jpeg(out_dir, twin, observations, frames,
                                         sizes.record_steps)
                    else:
                        r = _record_raw(out_dir, frames, sizes.record_steps, kind, opts)
                    r.update(storage=label, content=content)
                    cases.append(r)
                    step = r["step_ms"]
                    rows.append((label, content, step["p50"], step["p99"],  # type: ignore[index]
                                 r["steps_per_s"], r["frames_per_s"], r["mb_per_frame"],
                                 r["mb_per_s_at_30fps"], r["read_ms_per_frame"],
                                 "yes" if r["sustains_2x30fps"] else "NO"))
            # End to end: the twin rendering both cameras and the writer recording them, as
            # `robograsp collect` does (physics, IK and expert included).
            e2e_rows = []
            e2e: list[dict[str, object]] = []
            results["collect_end_to_end"] = e2e
            for w, h in RESOLUTIONS:
                _log(f"record: collect(record=True) at {w}x{h}, {RECORD_FPS:g} fps")
                folder = out_dir / f"collect_{w}x{h}"
                t0 = time.perf_counter()
                r = collect(CollectConfig(task="pick_cup", episodes=sizes.collect_episodes,
                                          out=folder, seed=0, fps=RECORD_FPS,
                                          scene=SceneConfig(image_width=w, image_height=h)),
                            progress=False)
                wall = time.perf_counter() - t0
                steps = 0
                size = 0
                for path in r.paths:
                    with EpisodeReader(path) as ep:
                        steps += ep.num_images("front")
                    size += path.stat().st_size
                case = {"width": w, "height": h, "fps": RECORD_FPS, "episodes": r.episodes,
                        "steps": steps, "wall_s": wall, "steps_per_s": steps / wall,
                        "frames_per_s": 2 * steps / wall, "mb_per_frame": size / steps / 2 / MB,
                        "sustains_2x30fps": bool(steps / wall >= RECORD_FPS)}
                e2e.append(case)
                e2e_rows.append((f"{w}x{h}", r.episodes, steps, wall, case["steps_per_s"],
                                 case["frames_per_s"], case["mb_per_frame"],
                                 "yes" if case["sustains_2x30fps"] else "NO"))
        finally:
            shutil.rmtree(out_dir, ignore_errors=True)
    finally:
        twin.close()
    md = (f"### Recording (2 cameras x {width}x{height}, {sizes.record_steps} steps, "
          "file fsync'ed)\n\n"
          + _table(("storage", "content", "add_step p50 ms", "p99 ms", "steps/s", "frames/s",
                    "MB/frame", "MB/s at 2x30 fps", "read+decode ms/frame",
                    "sustains 2x30 fps"), rows)
          + f"\n\n### Twin recording end to end (collect(record=True), pick_cup, "
          f"{RECORD_FPS:g} fps, front + wrist)\n\n"
          + _table(("size", "episodes", "steps", "wall s", "steps/s", "frames/s", "MB/frame",
                    "2x30 fps in real time"), e2e_rows))
    return results, md


# --- c. IK --------------------------------------------------------------------------------
def bench_ik(robot: RobotSpec, sizes: Sizes) -> tuple[dict[str, object], str]:
    """IK steps at 100 Hz driving the twin's arm (as EEController does) round a circle.

    Two errors: the IK's own (its commanded configuration's tool vs the target) and the
    twin's (the simulated arm's measured tool vs the target, servo lag included).
    """
    ik = IKController(robot)
    dt = 0.01  # EEController's default ik_hz = 100
    center = np.array([0.48, 0.0, 0.20])
    radius = 0.10
    results: dict[str, object] = {"dt": dt, "center": center.tolist(), "radius": radius,
                                  "orientation": TOP_DOWN.tolist(),
                                  "scene": "pick_cup / grey_mug (mug below the circle)"}
    cases: list[dict[str, object]] = []
    results["cases"] = cases
    rows = []
    twin = _make_twin(robot, "pick_cup", "grey_mug", 0)
    try:
        for period in (4.0, 2.0):
            def target_at(t: float, period: float = period) -> Pose:
                a = 2 * np.pi * t / period
                return Pose.make(center + radius * np.array([np.cos(a), np.sin(a), 0.0]),
                                 TOP_DOWN)

            twin.reset(get_task("pick_cup").placement("grey_mug", 0, np.random.default_rng(0)))
            controller = EEController(twin, ik)  # re-seeds the IK from the twin's arm
            controller.run(target_at(0.0).pos, 0.0, 2.5)  # get onto the circle and settle
            settled_mm = float(np.linalg.norm(twin.ee_pose().pos - target_at(0.0).pos)) * 1e3
            times, ik_err, arm_err, rot_err = [], [], [], []
            n = int(round(sizes.ik_periods * period / dt))
            for k in range(1, n + 1):
                target = target_at(k * dt)
                t0 = time.perf_counter()
                q = ik.step(target, dt)
                times.append(time.perf_counter() - t0)
                fk = ik.fk()
                ik_err.append(float(np.linalg.norm(fk.pos - target.pos)))
                rot_err.append(rotation_angle(fk.quat, target.quat))
                twin.command(q, 0.0)
                twin.step(dt)
                arm_err.append(float(np.linalg.norm(twin.ee_pose().pos - target.pos)))
            ie = np.asarray(ik_err) * 1e3
            ae = np.asarray(arm_err) * 1e3
            re = np.degrees(rot_err)
            s = _stats_ms(times)
            speed = 2 * np.pi * radius / period

            def summary(e: np.ndarray) -> dict[str, float]:
                return {"mean": float(e.mean()), "p99": float(np.percentile(e, 99)),
                        "max": float(e.max())}

            cases.append({
                "period_s": period, "speed_m_s": speed, "step_ms": s,
                "settled_static_err_mm": settled_mm,
                "ik_pos_err_mm": summary(ie), "twin_pos_err_mm": summary(ae),
                "ik_rot_err_deg": {"mean": float(re.mean()), "max": float(re.max())}})
            rows.append((f"{speed:.3f}", s["n"], s["p50"], s["p99"], s["max"],
                         float(ie.mean()), float(ie.max()), float(ae.mean()),
                         float(np.percentile(ae, 99)), float(ae.max()), settled_mm))
    finally:
        twin.close()
    md = ("### IK (IKController.step at 100 Hz driving the twin, top-down tool, circle "
          "r = 0.10 m at z = 0.20 m around (0.48, 0))\n\n"
          + _table(("speed m/s", "steps", "p50 ms", "p99 ms", "max ms", "IK err mean mm",
                    "IK err max mm", "arm err mean mm", "arm err p99 mm", "arm err max mm",
                    "arm err at rest mm"),
                   rows))
    return results, md


# --- d. physics ---------------------------------------------------------------------------
def bench_physics(robot: RobotSpec, sizes: Sizes) -> tuple[dict[str, object], str]:
    task = get_task("pick_cup")
    ik = IKController(robot)
    ik_dt = 0.01
    cases: list[dict[str, object]] = []
    results: dict[str, object] = {"physics_hz": SceneConfig().physics_hz, "cases": cases}
    rows = []

    # Idle: arm holding home, the cup resting on the table.
    twin = _make_twin(robot, "pick_cup", "grey_mug", 0)
    try:
        n = int(round(sizes.physics_idle_s / ik_dt))
        t0 = time.perf_counter()
        for _ in range(n):
            twin.step(ik_dt)
        wall = time.perf_counter() - t0
        ms_per_s = wall / twin.time * 1e3
        cases.append({"case": "idle, grey_mug", "sim_s": twin.time,
                      "physics_ms_per_sim_s": ms_per_s})
        rows.append(("idle (arm at home)", "grey_mug", twin.time, ms_per_s, "-", "-",
                     1e3 / ms_per_s))
    finally:
        twin.close()

    # Expert grasps: physics timed apart from the IK that drives it.
    for target in task.target_names:
        twin = _make_twin(robot, "pick_cup", target, 0)
        physics_s = ik_s = sim_s = 0.0
        loop_s = 0.0
        successes = 0
        try:
            for ep in range(sizes.physics_episodes):
                rng = np.random.default_rng([0, ep])
                n_layouts = len(task.target(target).layouts)
                twin.reset(task.placement(target, ep % n_layouts, rng))
                controller = EEController(twin, ik)
                expert = ScriptedExpert(twin, target, rng, twin.ee_pose().pos)
                success = SuccessMonitor(twin, target)
                start = time.perf_counter()
                done_at = None
                while twin.time < 15.0:
                    position, gripper = expert.act(0.1)
                    goal = Pose.make(position, controller.orientation)
                    for _ in range(10):
                        t0 = time.perf_counter()
                        q = ik.step(goal, ik_dt)
                        t1 = time.perf_counter()
                        twin.command(q, gripper)
                        twin.step(ik_dt)
                        t2 = time.perf_counter()
                        ik_s += t1 - t0
                        physics_s += t2 - t1
                        success.update()
                    if success.success and done_at is None:
                        done_at = twin.time
                    if done_at is not None and twin.time - done_at >= 0.3:
                        break
                loop_s += time.perf_counter() - start
                sim_s += twin.time
                successes += int(success.success)
        finally:
            twin.close()
        case = {"case": "expert grasp", "target": target, "episodes": sizes.physics_episodes,
                "successes": successes, "sim_s": sim_s,
                "physics_ms_per_sim_s": physics_s / sim_s * 1e3,
                "ik_ms_per_sim_s": ik_s / sim_s * 1e3,
                "loop_ms_per_sim_s": loop_s / sim_s * 1e3}
        cases.append(case)
        rows.append(("expert grasp", target, sim_s, case["physics_ms_per_sim_s"],
                     case["ik_ms_per_sim_s"], case["loop_ms_per_sim_s"],
                     sim_s / loop_s))
    md = (f"### Physics (pick_cup scenes, {SceneConfig().physics_hz:.0f} Hz, no rendering)\n\n"
          + _table(("case", "target", "sim s", "physics ms/sim s", "IK ms/sim s",
                    "whole loop ms/sim s", "x real time"), rows))
    return results, md


# --- e. expert success --------------------------------------------------------------------
def bench_expert(sizes: Sizes, seed: int = 0) -> tuple[dict[str, object], str]:
    results: dict[str, object] = {"seed": seed, "required_success": REQUIRED_SUCCESS,
                                  "required_episodes": REQUIRED_EPISODES}
    tasks: list[dict[str, object]] = []
    results["tasks"] = tasks
    rows = []
    all_ok = True
    for task_name, n in sizes.expert_episodes.items():
        _log(f"expert: {task_name} x {n}")
        t0 = time.perf_counter()
        r = collect(CollectConfig(task=task_name, episodes=n, record=False, seed=seed),
                    progress=False)
        wall = time.perf_counter() - t0
        attempts = sum(s.grasp_attempts for s in r.per_target.values())
        grasps = sum(s.grasp_successes for s in r.per_target.values())
        targets = {}
        for name, s in r.per_target.items():
            tsr = s.successes / s.episodes
            gsr = s.grasp_successes / s.grasp_attempts if s.grasp_attempts else 0.0
            ok = tsr >= REQUIRED_SUCCESS and gsr >= REQUIRED_SUCCESS
            targets[name] = {**vars(s), "tsr": tsr, "gsr": gsr, "meets_95": ok}
            rows.append((task_name, name, s.episodes, f"{100 * tsr:.1f}% ({s.successes})",
                         f"{100 * gsr:.1f}% ({s.grasp_successes}/{s.grasp_attempts})", "",
                         "yes" if ok else "NO"))
        tsr = r.successes / r.episodes
        gsr = grasps / attempts if attempts else 0.0
        ok = (tsr >= REQUIRED_SUCCESS and gsr >= REQUIRED_SUCCESS
              and all(t["meets_95"] for t in targets.values()))
        enough = r.episodes >= REQUIRED_EPISODES
        all_ok &= ok and enough
        tasks.append({
            "task": task_name, "episodes": r.episodes, "successes": r.successes,
            "grasp_attempts": attempts, "grasp_successes": grasps, "tsr": tsr, "gsr": gsr,
            "wall_s": wall, "s_per_episode": wall / r.episodes, "meets_95": ok,
            "enough_episodes": enough, "per_target": targets})
        rows.append((f"**{task_name}**", "**all**", r.episodes,
                     f"**{100 * tsr:.1f}%** ({r.successes})",
                     f"**{100 * gsr:.1f}%** ({grasps}/{attempts})", f"{wall:.1f}",
                     ("yes" if ok else "NO") + ("" if enough else f" (< {REQUIRED_EPISODES} eps)")))
    results["all_meet_requirement"] = bool(all_ok)
    md = (f"### Scripted expert (collect(record=False), seed {seed})\n\n"
          + _table(("task", "target", "episodes", "TSR (successes)", "GSR (grasps/attempts)",
                    "wall s", ">= 95%"), rows))
    return results, md


# --- main ---------------------------------------------------------------------------------
def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.run",
                                     description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="small sizes (well under 1 min)")
    parser.add_argument("--only", default=",".join(BENCHMARKS),
                        help=f"comma-separated subset of {','.join(BENCHMARKS)}")
    parser.add_argument("--out", type=Path, default=None,
                        help="results JSON (default benchmarks/results.json, "
                             "benchmarks/results_quick.json with --quick)")
    parser.add_argument("--tmp", type=Path, default=None,
                        help="folder for the recording benchmark's scratch files")
    args = parser.parse_args(argv)
    chosen = [b.strip() for b in args.only.split(",") if b.strip()]
    unknown = sorted(set(chosen) - set(BENCHMARKS))
    if unknown:
        parser.error(f"unknown benchmark(s) {', '.join(unknown)}; valid: {', '.join(BENCHMARKS)}")
    sizes = QUICK if args.quick else FULL
    out = args.out or HERE / ("results_quick.json" if args.quick else "results.json")

    robot = load_robot_spec("rg6")
    info = machine_info()
    results: dict[str, object] = {"machine": info, "quick": args.quick,
                                  "command": "python -m benchmarks.run"
                                  + (" --quick" if args.quick else ""),
                                  "sizes": {k: v for k, v in vars(sizes).items()}}
    print(f"## RoboGrasp benchmarks ({info['date_utc']})\n")
    print(f"{info['cpu']}, {info['cores']} cores, {info['platform']}, MuJoCo {info['mujoco']}, "
          f"MUJOCO_GL={info['MUJOCO_GL']}\n", flush=True)
    started = time.perf_counter()
    for name in BENCHMARKS:
        if name not in chosen:
            continue
        _log(f"{name} ...")
        load_before = os.getloadavg()[0]
        t0 = time.perf_counter()
        if name == "render":
            res, md = bench_render(robot, sizes)
        elif name == "record":
            res, md = bench_record(robot, sizes, args.tmp)
        elif name == "ik":
            res, md = bench_ik(robot, sizes)
        elif name == "physics":
            res, md = bench_physics(robot, sizes)
        else:
            res, md = bench_expert(sizes)
        res["bench_wall_s"] = time.perf_counter() - t0
        # 1-min load average before and after: other processes on the machine skew timings.
        res["loadavg_1min"] = [load_before, os.getloadavg()[0]]
        results[name] = res
        if name == "render" and "gl_renderer" in res:
            info["gl_renderer"] = res["gl_renderer"]
        print(md + f"\n\n({res['bench_wall_s']:.0f} s; 1-min load average "
              f"{load_before:.2f} before, {res['loadavg_1min'][1]:.2f} after)\n", flush=True)
    results["total_wall_s"] = time.perf_counter() - started
    out.write_text(json.dumps(results, indent=2) + "\n")
    print(f"total {results['total_wall_s']:.0f} s; raw numbers in {out}")
    expert = results.get("expert")
    if isinstance(expert, dict) and not args.quick and not expert["all_meet_requirement"]:
        print("expert success below the 95% requirement", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
