"""`make bench`: rendering, recording, IK, physics, scripted-expert, detector and policy benchmarks.

    python -m benchmarks.run [--quick] [--only render,record,ik,physics,expert,detector,policy]
                             [--out FILE] [--tmp DIR]

Prints one markdown table per benchmark and writes the raw numbers to
benchmarks/results.json (benchmarks/results_quick.json with --quick, so a quick check never
overwrites the figures docs/benchmarks.md quotes). A full run takes a few minutes on two CPU
cores; --quick takes about a minute.

Benchmarks (one module each):
  render    benchmarks/bench_render.py: ms per Twin.render frame, front and wrist, 320x240
            and 640x480, along expert runs.
  record    benchmarks/bench_record.py: EpisodeWriter.add_step with two 640x480 cameras
            (JPEG-in-HDF5) on rendered frames plus sensor noise and on pure noise, against
            raw uint8 HDF5 frames (lzf, gzip-1, uncompressed); collect(record=True) end to
            end at 30 fps.
  ik        benchmarks/bench_ik.py: IKController.step at 100 Hz tracking a moving target,
            driving the twin's arm: step time, IK error, the arm's tracking error.
  physics   benchmarks/bench_physics.py: ms of CPU per simulated second of the pick_cup
            scenes, no rendering.
  expert    benchmarks/bench_expert.py: collect(record=False): TSR and GSR per task and
            target.
  detector  benchmarks/bench_detector.py: GraspDetector.detect on single 320x240 front
            frames at imgsz 320 and 256, CPU (throwaway 1-epoch weights).
  policy    benchmarks/bench_policy.py: training samples/s and Policy.act() latency of the
            cpu and paper presets (DP and RoboGrasp; 1 and all threads), CPU.
"""

from __future__ import annotations

import robograsp  # noqa: F401  (sets MUJOCO_GL before anything imports mujoco)

import argparse
import dataclasses
import json
import os
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path

from benchmarks.bench_detector import bench_detector
from benchmarks.bench_expert import bench_expert
from benchmarks.bench_ik import bench_ik
from benchmarks.bench_physics import bench_physics
from benchmarks.bench_policy import bench_policy
from benchmarks.bench_record import bench_record
from benchmarks.bench_render import bench_render
from benchmarks.common import FULL, HERE, QUICK, BenchResult, Sizes, log, machine_info
from robograsp.sim.robot_spec import RobotSpec, load_robot_spec

Bench = Callable[[RobotSpec, Sizes, Path | None], BenchResult]

# In running order; each gets (robot, sizes, scratch folder for --tmp).
BENCHES: dict[str, Bench] = {
    "render": lambda robot, sizes, _tmp: bench_render(robot, sizes),
    "record": bench_record,
    "ik": lambda robot, sizes, _tmp: bench_ik(robot, sizes),
    "physics": lambda robot, sizes, _tmp: bench_physics(robot, sizes),
    "expert": lambda _robot, sizes, _tmp: bench_expert(sizes),
    "detector": bench_detector,
    "policy": bench_policy,
}
BENCHMARKS = tuple(BENCHES)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.run",
                                     description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="small sizes")
    parser.add_argument("--only", default=",".join(BENCHMARKS),
                        help=f"comma-separated subset of {','.join(BENCHMARKS)}")
    parser.add_argument("--out", type=Path, default=None,
                        help="results JSON (default benchmarks/results.json, "
                             "benchmarks/results_quick.json with --quick)")
    parser.add_argument("--tmp", type=Path, default=None,
                        help="folder for the recording and detector benchmarks' scratch files")
    parser.add_argument("--policy-threads", default=None,
                        help="torch thread counts the policy benchmark times, e.g. 1 or 1,2 "
                             "(default: 1 and all cores; on a busy machine use 1)")
    args = parser.parse_args(argv)
    chosen = [b.strip() for b in args.only.split(",") if b.strip()]
    unknown = sorted(set(chosen) - set(BENCHMARKS))
    if unknown:
        parser.error(f"unknown benchmark(s) {', '.join(unknown)}; valid: {', '.join(BENCHMARKS)}")
    sizes = QUICK if args.quick else FULL
    if args.policy_threads:
        sizes = dataclasses.replace(sizes, policy_threads=tuple(
            int(t) for t in args.policy_threads.split(",")))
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
    for name, bench in BENCHES.items():
        if name not in chosen:
            continue
        log(f"{name} ...")
        load_before = os.getloadavg()[0]
        t0 = time.perf_counter()
        res, md = bench(robot, sizes, args.tmp)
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
