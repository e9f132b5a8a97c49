"""Detector training with `robograsp detector train`'s defaults, per task: held-out mAP50
per epoch, plotted to docs/images/detector_training.png.

    python -m benchmarks.detector_training --work /tmp/dettrain      # ~50 min on 2 cores
    python -m benchmarks.detector_training --work /tmp/dettrain --tasks pick_cup
    python -m benchmarks.detector_training --work /tmp/dettrain --plot-only

Per task: 50 seeded expert episodes (`robograsp collect --seed 1`), 500 frames exported
(`detector export`: 10 per episode, 80/20 split by episode stratified by target), then
`detector train --json` with defaults (other arguments are passed on to `detector train`,
e.g. `--imgsz 416`). Episodes and datasets already in WORK are reused; each task's result
is printed and written to WORK/result_TASK.json as it finishes, and, for a run with the
defaults, merged into benchmarks/results_detector_training.json with the defaults it ran
with, the date and the commit: the record the README's mAP figures are checked against
(tests/detection/test_documented_map.py).
"""

from __future__ import annotations

import argparse
import csv
import json
import subprocess
import sys
from pathlib import Path

TASKS = ("pick_big", "pick_cup", "pick_goods")
ROOT = Path(__file__).resolve().parents[1]
PLOT = ROOT / "docs" / "images" / "detector_training.png"
RECORD = ROOT / "benchmarks" / "results_detector_training.json"


def defaults() -> dict[str, object]:
    """`detector train`'s defaults, as the record keeps them (the data path excluded)."""
    from dataclasses import fields

    from robograsp.detection.train import DetectorTrainConfig

    return {f.name: f.default for f in fields(DetectorTrainConfig)
            if f.init and f.name not in ("data", "out", "weights")}


def head_commit() -> str:
    return subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"],
                          capture_output=True, text=True).stdout.strip()


def record(task: str, result: dict[str, object], episodes: int, frames: int,
           commit: str) -> None:
    """commit: the checkout's HEAD when the run started (the code that trained)."""
    import datetime

    runs = json.loads(RECORD.read_text()) if RECORD.is_file() else {}
    runs[task] = {"map50": result["map50"], "map50_95": result["map50_95"],
                  "seconds": result["seconds"], "episodes": episodes, "frames": frames,
                  "defaults": defaults(), "commit": commit,
                  "finished": datetime.datetime.now(datetime.timezone.utc)
                  .strftime("%Y-%m-%d %H:%M UTC")}
    RECORD.write_text(json.dumps(runs, indent=1, sort_keys=True) + "\n")


def _cli(*args: str) -> str:
    exe = Path(sys.executable).with_name("robograsp")
    out = subprocess.run([str(exe), *args], check=True, capture_output=True, text=True)
    return out.stdout.strip().splitlines()[-1]


def run(work: Path, tasks: tuple[str, ...] = TASKS, episodes: int = 50, frames: int = 500,
        train_args: tuple[str, ...] = ()) -> dict[str, dict[str, object]]:
    results, commit = {}, head_commit()
    for task in tasks:
        eps, data, out = work / "episodes" / task, work / f"yolo_{task}", work / f"run_{task}"
        if not eps.is_dir():
            _cli("collect", "--task", task, "--episodes", str(episodes), "--seed", "1",
                 "--out", str(eps), "--json")
        if not (data / "data.yaml").is_file():
            _cli("detector", "export", str(eps), "--out", str(data), "--frames", str(frames),
                 "--json")
        results[task] = json.loads(_cli("detector", "train", "--data", str(data), "--out",
                                        str(out), *train_args, "--json"))
        (work / f"result_{task}.json").write_text(json.dumps(results[task]) + "\n")
        if not train_args:
            record(task, results[task], episodes, frames, commit)
        print(task, json.dumps(results[task]), flush=True)
    return results


def curves(work: Path) -> dict[str, list[tuple[int, float]]]:
    out = {}
    for task in TASKS:
        path = work / f"run_{task}" / "results.csv"
        if path.is_file():
            with path.open() as f:
                rows = list(csv.DictReader(f))
            key = next(k for k in rows[0] if "mAP50(B)" in k)
            out[task] = [(int(r["epoch"]), float(r[key])) for r in rows]
    return out


def plot(data: dict[str, list[tuple[int, float]]], path: Path = PLOT) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 3.6), dpi=120)
    for task, points in data.items():
        ax.plot([p[0] for p in points], [p[1] for p in points], marker=".", label=task)
    ax.axhline(0.98, color="grey", linestyle="--", linewidth=1, label="paper: mAP > 0.98")
    ax.set_xlabel("epoch")
    ax.set_ylabel("held-out mAP50")
    ax.set_ylim(0, 1.02)
    ax.set_title("yolo11n from scratch, detector train defaults, 2 CPU cores")
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)


def main() -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.detector_training")
    parser.add_argument("--work", type=Path, required=True)
    parser.add_argument("--tasks", nargs="+", choices=TASKS, default=list(TASKS))
    parser.add_argument("--episodes", type=int, default=50, help="collected per task")
    parser.add_argument("--frames", type=int, default=500, help="exported per task")
    parser.add_argument("--plot-only", action="store_true")
    args, train_args = parser.parse_known_args()
    if not args.plot_only:
        print(json.dumps(run(args.work, tuple(args.tasks), args.episodes, args.frames,
                             tuple(train_args))))
    plot(curves(args.work))
    print(f"wrote {PLOT}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
