"""Grasp detector inference: GraspDetector.detect on single 320x240 RGB frames rendered by
the twin's front camera, at imgsz 320 and 256, on the CPU.

Weights come from a throwaway YOLO11n trained for one epoch per inference size on a tiny
dataset exported from a few recorded pick_goods episodes (as tests/conftest.py's
`tiny_detector` does), in a scratch folder that is deleted afterwards. The network's
forward pass costs the same whatever its weights; only the boxes above the confidence
threshold, which go on to NMS, depend on training. Their count is reported, and a case at
conf 0.001 (many more boxes per frame) shows what more boxes add.
"""

from __future__ import annotations

import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

from benchmarks.common import (BenchResult, Sizes, log, make_twin, run_expert_episode,
                               stats_ms, table)
from robograsp.collect import CollectConfig, collect
from robograsp.control.ik import IKController
from robograsp.detection.detector import GraspDetector
from robograsp.detection.export import ExportConfig, export_yolo_dataset
from robograsp.detection.offline import ultralytics_yolo
from robograsp.detection.train import DetectorTrainConfig, train_detector
from robograsp.sim.robot_spec import RobotSpec
from robograsp.sim.scene import SceneConfig

IMGSZ = (320, 256)
TASK, TARGET = "pick_goods", "chocolate_bar"
WARMUP_CALLS = 5  # after the first call (model set-up), before timing
CONF = 0.25  # GraspDetector's default confidence threshold


def _front_frames(robot: RobotSpec) -> list[np.ndarray]:
    """Front-camera frames (320x240 RGB) at every 10 Hz step of one pick_goods expert run."""
    scene = SceneConfig(image_width=320, image_height=240)
    twin = make_twin(robot, TASK, TARGET, 0, scene)
    frames: list[np.ndarray] = []
    try:
        run_expert_episode(twin, IKController(robot), np.random.default_rng([1, 0]), 10.0,
                           lambda _i: frames.append(twin.render("front").copy()))
    finally:
        twin.close()
    return frames


def _time_detect(detector: GraspDetector, frames: list[np.ndarray], n: int,
                 threads: int | None = None) -> dict[str, object]:
    """First call (predictor set-up, which also sets torch's thread count) apart, then
    `threads` torch threads if given, a few warm-up calls, and n timed single-frame detect()
    calls cycling through the frames."""
    import torch

    detect = detector.detect
    t0 = time.perf_counter()
    detect([frames[0]])
    first_ms = (time.perf_counter() - t0) * 1e3
    if threads is not None:
        torch.set_num_threads(threads)
    for i in range(WARMUP_CALLS):
        detect([frames[i % len(frames)]])
    times, boxes = [], []
    for i in range(n):
        f = frames[i % len(frames)]
        t0 = time.perf_counter()
        detect([f])
        times.append(time.perf_counter() - t0)
    for f in frames:  # boxes above the confidence threshold (untimed)
        boxes.append(len(detector.detect_all([f])[0]))
    s = stats_ms(times)
    return {"first_call_ms": first_ms, "ms": s, "hz_mean": 1e3 / s["mean"],
            "hz_p50": 1e3 / s["p50"], "boxes_per_frame_mean": float(np.mean(boxes))}


def bench_detector(robot: RobotSpec, sizes: Sizes, tmp_root: Path | None) -> BenchResult:
    scratch = Path(tempfile.mkdtemp(prefix="robograsp_bench_detector_", dir=tmp_root))
    cases: list[dict[str, object]] = []
    rows = []
    try:
        log(f"detector: collect {sizes.detector_episodes} {TASK} episodes, export")
        collect(CollectConfig(task=TASK, episodes=sizes.detector_episodes,
                              out=scratch / "episodes", seed=11), progress=False)
        export = export_yolo_dataset(ExportConfig(dirs=(scratch / "episodes",),
                                                  out=scratch / "yolo", frames=30,
                                                  val_fraction=0.4))
        frames = _front_frames(robot)
        ultralytics_yolo()  # first import of Ultralytics: with its offline switches set
        import torch  # only now: the other benchmarks never load it
        import ultralytics

        results: dict[str, object] = {
            "task": TASK, "frames": f"{len(frames)} front-camera frames, 320x240 RGB, one "
            f"{TARGET} expert episode at 10 Hz", "calls_per_case": sizes.detector_frames,
            "warmup_calls": WARMUP_CALLS, "device": "cpu", "model": "yolo11n.yaml",
            "train_epochs": 1, "train_frames": export.train_frames,
            "val_frames": export.val_frames, "torch": torch.__version__,
            "ultralytics": ultralytics.__version__, "cases": cases}
        for imgsz in IMGSZ:
            log(f"detector: train yolo11n, 1 epoch at imgsz {imgsz}")
            trained = train_detector(DetectorTrainConfig(
                data=export.data_yaml, out=scratch / f"run_{imgsz}", epochs=1, imgsz=imgsz,
                batch=8), verbose=False)
            # (label, torch threads or None for Ultralytics' choice, confidence threshold)
            variants: list[tuple[str, int | None, float]] = [("default", None, CONF)]
            if imgsz == IMGSZ[0]:
                variants += [("2 torch threads", 2, CONF), ("conf 0.001", None, 0.001)]
            for label, threads, conf in variants:
                log(f"detector: detect() at imgsz {imgsz}, {label}")
                detector = GraspDetector(trained.weights, device="cpu", imgsz=imgsz,
                                         conf=conf)
                r = _time_detect(detector, frames, sizes.detector_frames, threads)
                r.update(case=label, imgsz=imgsz, conf=conf,
                         torch_threads=torch.get_num_threads(),
                         threads_set_by=("ultralytics (cpu_count - 1)" if threads is None
                                         else "benchmark"),
                         train_s=trained.seconds, map50_throwaway=trained.map50)
                cases.append(r)
                s = r["ms"]
                rows.append((imgsz, label, r["torch_threads"], f"{conf:g}",
                             s["n"], s["p50"], s["p99"], s["mean"],  # type: ignore[index]
                             r["first_call_ms"], r["hz_mean"], r["hz_p50"],
                             r["boxes_per_frame_mean"]))
                del detector
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    md = ("### Grasp detector inference (GraspDetector.detect, one 320x240 front frame per "
          "call, CPU)\n\n"
          + table(("imgsz", "case", "torch threads", "conf", "calls", "p50 ms", "p99 ms",
                   "mean ms", "first call ms", "Hz (1/mean)", "Hz (1/p50)", "boxes/frame"), rows))
    return results, md
