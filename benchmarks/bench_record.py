"""Recording throughput: EpisodeWriter.add_step with two 640x480 cameras (JPEG-in-HDF5) on
rendered twin frames plus mild sensor noise and on pure random noise (worst case), against
raw uint8 HDF5 frames (lzf, gzip-1, uncompressed) written directly with h5py; and
collect(record=True) end to end (twin rendering + recording) at 30 fps."""

from __future__ import annotations

import os
import shutil
import tempfile
import time
from pathlib import Path

import h5py
import numpy as np

from benchmarks.common import (MB, RECORD_FPS, RESOLUTIONS, BenchResult, Sizes, log,
                               make_twin, run_expert_episode, stats_ms, table)
from robograsp.actions import ACTION_LAYOUT
from robograsp.collect import CollectConfig, collect
from robograsp.control.ik import IKController
from robograsp.data.meta import CameraInfo, EpisodeMeta
from robograsp.data.reader import EpisodeReader
from robograsp.data.writer import EpisodeWriter
from robograsp.sim.observe import Observation, observe
from robograsp.sim.robot_spec import RobotSpec
from robograsp.sim.scene import SceneConfig
from robograsp.sim.twin import Twin

NOISE_SIGMA = 3.0  # [grey levels] Gaussian sensor noise added to rendered frames


def _frame_pool(robot: RobotSpec, width: int, height: int
                ) -> tuple[list[Observation], dict[str, list[np.ndarray]], Twin]:
    """Observations and rendered frames at every control step of one expert episode."""
    twin = make_twin(robot, "pick_cup", "grey_mug", 0,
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
    s = stats_ms(step_times)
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


def bench_record(robot: RobotSpec, sizes: Sizes, tmp_root: Path | None) -> BenchResult:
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
                    log(f"record: {label} / {content}")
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
                log(f"record: collect(record=True) at {w}x{h}, {RECORD_FPS:g} fps")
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
          + table(("storage", "content", "add_step p50 ms", "p99 ms", "steps/s", "frames/s",
                   "MB/frame", "MB/s at 2x30 fps", "read+decode ms/frame",
                   "sustains 2x30 fps"), rows)
          + f"\n\n### Twin recording end to end (collect(record=True), pick_cup, "
          f"{RECORD_FPS:g} fps, front + wrist)\n\n"
          + table(("size", "episodes", "steps", "wall s", "steps/s", "frames/s", "MB/frame",
                   "2x30 fps in real time"), e2e_rows))
    return results, md

