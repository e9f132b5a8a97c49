"""Policies on the CPU: training samples/s and Policy.act() latency for the `cpu` and
`paper` presets, DP and RoboGrasp, 1 and all torch threads.

Training runs `train_policy` itself (data pipeline, crops, EMA, optimiser) on a few recorded
pick_big episodes; samples/s comes from the metrics file with the first logging interval
(allocator and thread-pool warm-up) left out. act() is timed on a real front + wrist
observation after a few warm-up calls; it includes the DDIM loop (the preset's inference
steps) and un-normalisation. The numbers are for this machine's CPU only; when a GPU is lent
(the device tool), the same module runs with --device cuda. RoboGrasp's act() is timed
again with classifier-free guidance on the box (w = 2), which doubles the noise net's batch.

On a shared machine wall times stretch with the load; with one torch thread the CPU time of
the process does not, so the table also gives samples per CPU-second and act()'s CPU time.
"""

from __future__ import annotations

import os
import shutil
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from benchmarks.common import BenchResult, Sizes, log, stats_ms, table
from robograsp.collect import CollectConfig, collect
from robograsp.data import schema
from robograsp.data.reader import EpisodeReader
from robograsp.policies.config import preset
from robograsp.policies.dataset import find_episodes
from robograsp.policies.model import count_parameters
from robograsp.policies.policy import Policy, PolicyObservation
from robograsp.policies.train import read_metrics, train_policy
from robograsp.sim.robot_spec import RobotSpec

WARMUP_ACTS = 3
GUIDANCE = 2.0  # the box guidance weight the committed variant results use


def _observation(episodes: Path) -> PolicyObservation:
    with EpisodeReader(find_episodes([episodes])[0]) as ep:
        t = len(ep) // 2
        return PolicyObservation({c: ep.image(c, t) for c in ep.camera_names},
                                 ep.array(schema.EE_POSE)[t],
                                 float(ep.array(schema.GRIPPER)[t, 0]),
                                 ep.array(schema.GRASP_BOX)[t])


def _time_acts(policy: Policy, obs: PolicyObservation, acts: int,
               device: str) -> tuple[list[float], list[float]]:
    """Wall and process-CPU seconds of `acts` act() calls from a reset policy (a full plan
    each), after a few warm-up calls."""
    for _ in range(WARMUP_ACTS):
        policy.reset()
        policy.act(obs)
    times, cpu_times = [], []
    for _ in range(acts):
        policy.reset()
        t0, c0 = time.perf_counter(), time.process_time()
        policy.act(obs)
        if device.startswith("cuda"):
            torch.cuda.synchronize()
        times.append(time.perf_counter() - t0)
        cpu_times.append(time.process_time() - c0)
    return times, cpu_times


def _case(episodes: Path, scratch: Path, preset_name: str, policy: str, threads: int,
          steps: int, acts: int, device: str, batch: int | None = None) -> dict[str, object]:
    chosen = preset(preset_name, policy)
    log_every = max(1, steps // 4) if steps >= 4 else 1
    tcfg = replace(chosen.train, steps=steps, log_every=log_every, checkpoint_every=steps,
                   num_threads=threads, warmup_steps=1,
                   batch_size=batch or chosen.train.batch_size)
    out = scratch / f"{preset_name}_{policy}_{threads}"
    t0, c0 = time.perf_counter(), time.process_time()
    result = train_policy([episodes], chosen.policy, tcfg, out, device=device, progress=False)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    rows = read_metrics(out)[1:] or read_metrics(out)
    sps = float(np.mean([r["samples_per_s"] for r in rows]))
    policy_obj = Policy.load(result.checkpoint, device=device)
    torch.set_num_threads(threads)
    obs = _observation(episodes)
    times, cpu_times = _time_acts(policy_obj, obs, acts, device)
    guided: dict[str, object] = {}
    if policy == "robograsp":
        # Classifier-free guidance on the box (docs/policies.md): each plan runs the noise
        # net on twice the batch; timed on the same checkpoint and observation.
        g_times, g_cpu = _time_acts(Policy.load(result.checkpoint, device=device,
                                                box_guidance=GUIDANCE), obs, acts, device)
        guided = {"act_guided_ms": stats_ms(g_times), "act_guided_cpu_ms": stats_ms(g_cpu),
                  "box_guidance": GUIDANCE}
    return guided | {"preset": preset_name, "policy": policy, "threads": threads, "device": device,
            "batch_size": tcfg.batch_size, "steps": steps, "train_wall_s": wall,
            "samples_per_s": sps, "parameters": count_parameters(policy_obj.model),
            # Samples per CPU-second of the whole call (loading the episodes included): with
            # one thread, the rate an idle core would give, whatever else the machine runs.
            "samples_per_cpu_s": steps * tcfg.batch_size / cpu,
            "act_ms": stats_ms(times),
            # CPU time of the calling process: with one thread, what the wall time would be
            # on an idle core (a loaded machine stretches the wall time, not this).
            "act_cpu_ms": stats_ms(cpu_times),
            "inference_steps": chosen.policy.num_inference_steps,
            "image_size": list(chosen.policy.crop_size), "backbone": chosen.policy.backbone}


def bench_policy(robot: RobotSpec, sizes: Sizes, tmp_root: Path | None,
                 device: str = "cpu") -> BenchResult:
    del robot
    scratch = Path(tempfile.mkdtemp(prefix="robograsp_bench_policy_", dir=tmp_root))
    cores = len(os.sched_getaffinity(0))
    try:
        log("policy: recording 5 pick_big episodes")
        episodes = scratch / "episodes"
        collect(CollectConfig(task="pick_big", episodes=5, out=episodes, seed=2),
                progress=False)
        cases = []
        threads = sizes.policy_threads or tuple(sorted({1, cores}))
        plan = [("cpu", p, th, sizes.policy_train_steps, sizes.policy_act_calls, None)
                for p in ("dp", "robograsp") for th in threads]
        # The paper preset on a CPU is for reference only: 3 steps at batch 8 (its batch of
        # 64 takes minutes a step here); the table names the batch used.
        plan += [("paper", "robograsp", max(threads), 3, max(3, sizes.policy_act_calls // 5), 8)]
        for name, policy, threads, steps, acts, batch in plan:
            log(f"policy: {name} {policy}, {threads} thread(s), {steps} steps")
            cases.append(_case(episodes, scratch, name, policy, threads, steps, acts, device,
                               batch))
    finally:
        torch.set_num_threads(cores)
        shutil.rmtree(scratch, ignore_errors=True)
    rows = [(c["preset"], c["policy"], c["threads"], c["backbone"],
             "x".join(map(str, c["image_size"])), f"{c['parameters'] / 1e6:.2f} M",
             c["batch_size"], c["samples_per_s"], c["samples_per_cpu_s"], c["act_ms"]["p50"],
             c["act_ms"]["p99"], c["act_cpu_ms"]["p50"],
             c["act_guided_cpu_ms"]["p50"] if "act_guided_cpu_ms" in c else "") for c in cases]
    md = ("### Policies (training samples/s, act() latency; " + device + ")\n\n"
          + table(["preset", "policy", "threads", "backbone", "crop", "params", "batch",
                   "train samples/s", "per CPU-s", "act p50 ms", "act p99 ms",
                   "act CPU p50 ms", f"act CPU p50 ms, box guidance {GUIDANCE:g}"], rows))
    return {"cases": cases, "device": device}, md
