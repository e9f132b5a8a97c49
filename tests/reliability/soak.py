"""The soak: `teleop-app --sim` under a lab session's load for a long time (`make soak`).

    python -m tests.reliability.soak [--minutes 30] [--episode-seconds 60] [--out DIR]

What runs: the real app in its own process (two twin cameras at 30 fps, the live YOLO11
detector, dashboard on) and, in this process, a headset over the real WebSocket: XR frames
at 120 Hz with the clutch held on a slow circle, so every frame moves the arm, and the
recording key pressed every `--episode-seconds` (stop + save, start the next). Every
`--sample-seconds` it reads the RSS of the app and its writer and loop processes, and
/api/status.

At the end: every saved episode must pass `robograsp dataset check`, no frame may have been
dropped, and RSS after the warm-up must stay flat within 5 %. Writes soak.json (samples,
episodes, summary), soak.png (RSS and loop timing over time) and prints the summary;
exits 1 when a criterion fails. Not part of `make test`: tests/reliability/test_soak.py
runs it for half a minute so the script cannot rot.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import aiohttp
import numpy as np

from robograsp.data import schema
from robograsp.data.check import check_dataset
from robograsp.data.reader import EpisodeReader
from tests.reliability.apps import AppProcess

RSS_TOLERANCE = 0.05  # flat within 5 % after the warm-up
REFERENCE_STALL_MS = 10.0  # a reference wake-up this late is listed with its time


@dataclass(frozen=True)
class SoakConfig:
    minutes: float = 30.0
    episode_seconds: float = 60.0
    pose_hz: float = 120.0
    fps: float = 30.0
    sample_seconds: float = 5.0
    warmup_seconds: float = 120.0  # RSS settles (allocator pools, first episodes)
    detector: Path | None = None  # None: train a tiny YOLO11n here first (real inference)
    out: Path = Path("soak")
    task: str = "pick_big"  # the detector's classes must be this task's


def rss_mb(pid: int) -> float:
    """Resident memory of a process and its children (the episode writer) [MB]."""
    total = 0
    for p in [pid, *_children(pid)]:
        try:
            for line in Path(f"/proc/{p}/status").read_text().splitlines():
                if line.startswith("VmRSS:"):
                    total += int(line.split()[1])
        except OSError:
            continue
    return total / 1024.0


def _children(pid: int) -> list[int]:
    kids: list[int] = []
    for task in Path(f"/proc/{pid}/task").glob("*"):
        try:
            kids += [int(c) for c in (task / "children").read_text().split()]
        except OSError:
            continue
    return kids + [g for k in kids for g in _children(k)]


def build_detector(work: Path, task: str) -> Path:
    """A YOLO11n trained briefly at 320 px: its inference costs what a real one does."""
    from robograsp.collect import CollectConfig, collect
    from robograsp.detection.export import ExportConfig, export_yolo_dataset
    from robograsp.detection.train import DetectorTrainConfig, train_detector

    collect(CollectConfig(task=task, episodes=4, out=work / "episodes", seed=3),
            progress=False)
    data = export_yolo_dataset(ExportConfig(dirs=(work / "episodes",), out=work / "yolo",
                                            frames=24, val_fraction=0.25)).data_yaml
    return train_detector(DetectorTrainConfig(data=data, out=work / "run", epochs=1,
                                              imgsz=320, batch=8), verbose=False).weights


def circle_frame(seq: int, t: float) -> str:
    """An XR frame with the clutch held, the hand on a 10 cm circle every 8 s at time t [s];
    `t` in the message is the sender's clock [ms], as the headset page sends it."""
    a = 2 * math.pi * t / 8.0
    pos = [0.05 * math.cos(a), 1.2 + 0.05 * math.sin(a), -0.3]
    return json.dumps({"v": 1, "type": "xr_frame", "seq": seq, "t": time.monotonic() * 1e3,
                       "head": {"p": [0, 1.6, 0], "q": [0, 0, 0, 1]},
                       "controllers": {"right": {"p": pos, "q": [0, 0, 0, 1],
                                                 "buttons": [0, 1, 0, 0, 0, 0]}}})


class Soak:
    def __init__(self, cfg: SoakConfig, app: AppProcess) -> None:
        self.cfg, self.app = cfg, app
        self.samples: list[dict[str, float]] = []
        self.sent = 0
        self.late_sends = 0  # pose frames this driver sent more than one period late
        self.toggles: list[float] = []
        self._t0 = time.monotonic()

    @property
    def t0(self) -> float:
        """time.monotonic() at the start of the run (t = 0 of samples and toggles)."""
        return self._t0

    async def run(self) -> None:
        url = f"{self.app.base}/ws?client=headset"
        async with aiohttp.ClientSession() as session, session.ws_connect(url) as ws:
            self._t0 = time.monotonic()
            await asyncio.gather(self._poses(ws), self._episodes(ws), self._sample(session),
                                 self._drain(ws))

    @property
    def _left(self) -> float:
        return self.cfg.minutes * 60.0 - (time.monotonic() - self._t0)

    async def _drain(self, ws: aiohttp.ClientWebSocketResponse) -> None:
        while self._left > 0:  # status messages: read them so the socket never backs up
            try:
                await ws.receive(timeout=1.0)
            except asyncio.TimeoutError:
                continue

    async def _poses(self, ws: aiohttp.ClientWebSocketResponse) -> None:
        period = 1.0 / self.cfg.pose_hz
        start = time.monotonic()
        while self._left > 0:
            now = time.monotonic()
            await ws.send_str(circle_frame(self.sent, now - start))
            self.sent += 1
            delay = start + self.sent * period - time.monotonic()
            if delay < -period:
                self.late_sends += 1
            await asyncio.sleep(max(0.0, delay))

    async def _key(self, ws: aiohttp.ClientWebSocketResponse) -> None:
        await ws.send_str(json.dumps({"v": 1, "type": "key", "key": " "}))
        self.toggles.append(time.monotonic() - self._t0)

    async def _episodes(self, ws: aiohttp.ClientWebSocketResponse) -> None:
        await asyncio.sleep(2.0)  # engaged and moving first
        await self._key(ws)  # start
        while self._left > self.cfg.episode_seconds + 1.0:
            await asyncio.sleep(self.cfg.episode_seconds)
            await self._key(ws)  # stop + save
            await asyncio.sleep(0.5)
            await self._key(ws)  # the next episode
        await asyncio.sleep(max(0.0, self._left - 1.0))
        await self._key(ws)  # save the last one

    async def _sample(self, session: aiohttp.ClientSession) -> None:
        while self._left > 0:
            await asyncio.sleep(min(self.cfg.sample_seconds, max(0.05, self._left)))
            async with session.get(f"{self.app.base}/api/status") as r:
                s = await r.json()
            self.samples.append({
                "t": time.monotonic() - self._t0, "rss_mb": rss_mb(self.app.pid),
                "loop_hz": s["loop_hz"], "latency_ms_p99": s["latency_ms_p99"],
                "loop_jitter_ms_p99": s["loop_jitter_ms_p99"], "pose_hz": s["pose_hz"],
                "detector_hz": s["detector_hz"] or 0.0, "recording": float(s["recording"]),
                "frames": s["frames"], "dropped": s["dropped_frames"],
                "episodes_saved": s["episodes_saved"],
                "skipped_slots": s["loop_skipped_slots"],
                "gc_full_collections": s["gc_full_collections"],
                "gc_full_pause_ms_max": s["gc_full_pause_ms_max"]})


def summarise(cfg: SoakConfig, soak: Soak, out: Path) -> dict[str, Any]:
    report = check_dataset(out)
    episodes = []
    for path in report.good:
        with EpisodeReader(path) as r:
            stamps = r.array(schema.TIMESTAMPS)
            episodes.append({"file": path.name, "frames": len(r),
                             "dropped": int(r.meta.extras.get("dropped_frames", 0)),
                             "seconds": float(stamps[-1]) if len(stamps) else 0.0,
                             "max_gap_s": float(np.diff(stamps).max()) if len(stamps) > 1
                             else 0.0})
    samples = soak.samples
    settled = [s for s in samples if s["t"] >= min(cfg.warmup_seconds,
                                                   0.3 * cfg.minutes * 60.0)]
    rss = np.array([s["rss_mb"] for s in settled]) if settled else np.zeros(1)
    head, tail = np.median(rss[:3]), np.median(rss[-3:])
    growth = float(tail / head - 1.0) if head else 0.0
    spread = float((rss.max() - rss.min()) / head) if head else 0.0
    dropped = sum(e["dropped"] for e in episodes)
    loop_hz = np.array([s["loop_hz"] for s in samples]) if samples else np.zeros(1)
    summary = {
        "minutes": cfg.minutes, "episode_seconds": cfg.episode_seconds,
        "episodes_saved": len(episodes), "episodes_bad": len(report.bad),
        "frames": sum(e["frames"] for e in episodes),
        "expected_frames_per_episode": cfg.fps * cfg.episode_seconds,
        "dropped_frames": dropped, "poses_sent": soak.sent, "late_pose_sends": soak.late_sends,
        "rss_mb_settled_start": float(head), "rss_mb_end": float(tail),
        "rss_growth": growth, "rss_spread": spread,
        "loop_hz_min": float(loop_hz.min()), "loop_hz_median": float(np.median(loop_hz)),
        "loop_jitter_ms_p99_max": max((s["loop_jitter_ms_p99"] for s in samples), default=0),
        "latency_ms_p99_max": max((s["latency_ms_p99"] for s in samples), default=0),
        "detector_hz_median": float(np.median([s["detector_hz"] for s in samples]))
        if samples else 0.0,
        "loop_skipped_slots": samples[-1]["skipped_slots"] if samples else 0,
        "gc_full_collections": samples[-1]["gc_full_collections"] if samples else 0,
        "gc_full_pause_ms_max": samples[-1]["gc_full_pause_ms_max"] if samples else 0.0,
    }
    failures = []
    if report.bad or not episodes:
        failures.append(f"{len(report.bad)} bad episodes, {len(episodes)} good")
    if dropped:
        failures.append(f"{dropped} dropped frames")
    if abs(growth) > RSS_TOLERANCE:
        failures.append(f"RSS grew {100 * growth:.1f} % after the warm-up")
    summary["failures"] = failures
    return {"config": {k: str(v) for k, v in asdict(cfg).items()}, "summary": summary,
            "episodes": episodes, "samples": samples, "toggles": soak.toggles}


def plot(result: dict[str, Any], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    samples = result["samples"]
    t = np.array([s["t"] for s in samples]) / 60.0
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    ax1.plot(t, [s["rss_mb"] for s in samples], color="tab:blue")
    ax1.set_ylabel("RSS, app + writer + loop [MB]")
    head = result["summary"]["rss_mb_settled_start"]
    ax1.axhspan(head * (1 - RSS_TOLERANCE), head * (1 + RSS_TOLERANCE), color="tab:blue",
                alpha=0.1, label="±5 % of the settled RSS")
    ax1.legend(loc="lower right")
    ax2.plot(t, [s["loop_jitter_ms_p99"] for s in samples], label="tick lateness p99")
    ax2.plot(t, [s["latency_ms_p99"] for s in samples], label="pose → command p99")
    ax2.set_ylabel("control loop [ms]")
    ax2.set_xlabel("minutes")
    ax3 = ax2.twinx()
    ax3.plot(t, [s["loop_hz"] for s in samples], color="tab:gray", alpha=0.6,
             label="loop rate")
    ax3.set_ylabel("loop rate [Hz]")
    ax3.set_ylim(0, 250)
    for x in result["toggles"][1::2]:  # saves
        ax1.axvline(x / 60.0, color="k", alpha=0.08)
    stalls = result.get("reference", {}).get("stalls", [])
    if stalls:
        st = np.array(stalls)
        ax2.plot(st[:, 0] / 60.0, st[:, 1], "rv", markersize=4,
                 label=f"reference thread stalls > {REFERENCE_STALL_MS:.0f} ms")
    lines = ax2.get_legend_handles_labels()[0] + ax3.get_legend_handles_labels()[0]
    ax2.legend(lines, [ln.get_label() for ln in lines], loc="upper right", fontsize=8)
    s = result["summary"]
    fig.suptitle(f"soak: {s['minutes']:.0f} min, {s['episodes_saved']} episodes, "
                 f"{s['dropped_frames']} dropped frames, RSS growth "
                 f"{100 * s['rss_growth']:+.1f} %", fontsize=11)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _start_reference(seconds: float) -> subprocess.Popen[str]:
    """benchmarks/rt_probe.py over the whole run: a thread alone in its own process at the
    loop's rate and priority. A stall it sees too is the machine's, not the app's."""
    return subprocess.Popen(
        [sys.executable, "-m", "benchmarks.rt_probe", "--seconds", str(seconds + 5.0),
         "--priority", "10", "--stall-ms", str(REFERENCE_STALL_MS)],
        stdout=subprocess.PIPE, text=True, cwd=Path(__file__).resolve().parents[2])


def _reference_stalls(probe: subprocess.Popen[str], soak: Soak) -> dict[str, Any]:
    try:
        out, _ = probe.communicate(timeout=60.0)
        data = json.loads(out)
    except (subprocess.TimeoutExpired, json.JSONDecodeError) as exc:
        probe.kill()
        return {"error": str(exc), "stalls": []}
    # The probe stamps with time.monotonic(), system-wide: onto the soak's time axis.
    data["stalls"] = [[t - soak.t0, late] for t, late in data["stalls"]]
    return data


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m tests.reliability.soak", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--minutes", type=float, default=30.0)
    p.add_argument("--episode-seconds", type=float, default=60.0)
    p.add_argument("--pose-hz", type=float, default=120.0)
    p.add_argument("--fps", type=float, default=30.0)
    p.add_argument("--sample-seconds", type=float, default=5.0)
    p.add_argument("--warmup-seconds", type=float, default=120.0)
    p.add_argument("--detector", type=Path, help="YOLO weights (default: train a tiny one)")
    p.add_argument("--out", type=Path, default=Path("soak"))
    p.add_argument("--task", default="pick_big", help="twin task (the detector's)")
    a = p.parse_args(argv)
    if a.detector is not None and not a.detector.is_file():
        p.error(f"--detector: weights file not found: {a.detector}")
    cfg = SoakConfig(a.minutes, a.episode_seconds, a.pose_hz, a.fps, a.sample_seconds,
                     a.warmup_seconds, a.detector, a.out, a.task)
    cfg.out.mkdir(parents=True, exist_ok=True)
    detector = cfg.detector or build_detector(Path(tempfile.mkdtemp(dir=cfg.out)), cfg.task)
    # A folder per run: the checks count this run's episodes only, and an earlier run's
    # recordings are never touched.
    recordings = cfg.out / f"recordings-{time.strftime('%Y%m%d-%H%M%S')}"
    app = AppProcess(cfg.out, recordings, fps=cfg.fps,
                     extra_args=("--detector", str(detector), "--task", cfg.task))
    print(f"soak: {cfg.minutes} min, app pid {app.pid}, recording to {recordings}",
          flush=True)
    soak = Soak(cfg, app)
    probe = _start_reference(cfg.minutes * 60.0)
    try:
        asyncio.run(soak.run())
        time.sleep(2.0)  # the last save
        code = app.stop()
    finally:
        app.kill()
    result = summarise(cfg, soak, recordings)
    result["reference"] = _reference_stalls(probe, soak)
    result["summary"]["reference_stalls"] = len(result["reference"]["stalls"])
    result["summary"]["app_exit_code"] = code
    result["machine"] = {"cpus": os.cpu_count(), "loadavg": os.getloadavg(),
                         "python": sys.version.split()[0]}
    (cfg.out / "soak.json").write_text(json.dumps(result, indent=1))
    plot(result, cfg.out / "soak.png")
    print(json.dumps(result["summary"]))
    return 1 if result["summary"]["failures"] else 0


if __name__ == "__main__":
    raise SystemExit(main())
