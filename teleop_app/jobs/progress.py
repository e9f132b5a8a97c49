"""A running job's progress (0..1) and its final result, read from what it writes.

    train           RUN/metrics.jsonl (last `step`) / RUN/config.json `train_config.steps`
    detector train  RUN/results.csv (one row per finished epoch) / --epochs
    eval, label     the tqdm-style "n/N" or "p%|" in the log, when there is one
    reproduce       OUT/stages/*.json (finished stages) / the stages of its plan
Every reader tolerates a file being written while it reads (a partial last line).
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

TAIL_BYTES = 64 * 1024
_PERCENT = re.compile(r"(\d{1,3})%\|")
_FRACTION = re.compile(r"\b(\d+)/(\d+)\b")


def read_tail(path: Path, max_bytes: int = TAIL_BYTES) -> str:
    """The last `max_bytes` of a text file ("" when absent); tqdm's \\r become newlines."""
    try:
        with open(path, "rb") as f:
            f.seek(0, 2)
            size = f.tell()
            f.seek(max(0, size - max_bytes))
            data = f.read()
    except OSError:
        return ""
    return data.decode("utf-8", errors="replace").replace("\r", "\n")


def tail_lines(path: Path, n: int = 40) -> list[str]:
    lines = [ln for ln in read_tail(path).splitlines() if ln.strip()]
    return lines[-n:]


def read_jsonl(path: Path) -> list[dict[str, Any]]:
    rows: list[dict[str, Any]] = []
    try:
        text = Path(path).read_text()
    except OSError:
        return rows
    for line in text.splitlines():
        try:
            row = json.loads(line)
        except json.JSONDecodeError:
            continue  # the line being written
        if isinstance(row, dict):
            rows.append(row)
    return rows


def last_json_line(log: Path) -> dict[str, Any] | None:
    """The command's final `--json` summary: the last line of the log that is a JSON
    object."""
    for line in reversed(read_tail(log).splitlines()):
        line = line.strip()
        if line.startswith("{") and line.endswith("}"):
            try:
                value = json.loads(line)
            except json.JSONDecodeError:
                continue
            if isinstance(value, dict):
                return value
    return None


def train_progress(run_dir: Path, total: int | None) -> float | None:
    if total is None:
        try:
            total = int(json.loads((run_dir / "config.json").read_text())
                        ["train_config"]["steps"])
        except (OSError, ValueError, KeyError, TypeError):
            return None
    rows = read_jsonl(run_dir / "metrics.jsonl")
    if not rows or not total:
        return 0.0 if total else None
    return min(1.0, float(rows[-1].get("step", 0)) / total)


def detector_progress(run_dir: Path, epochs: int | None) -> float | None:
    try:
        lines = (run_dir / "results.csv").read_text().strip().splitlines()
    except OSError:
        return 0.0
    if not epochs:
        return None
    return min(1.0, max(0, len(lines) - 1) / epochs)


def log_progress(log: Path) -> float | None:
    """From the newest tqdm bar ("42%|") or "n/N" counter in the log."""
    for line in reversed(read_tail(log, 8192).splitlines()):
        m = _PERCENT.search(line)
        if m:
            return min(1.0, int(m.group(1)) / 100.0)
        m = _FRACTION.search(line)
        if m and int(m.group(2)) > 0:
            return min(1.0, int(m.group(1)) / int(m.group(2)))
    return None


def reproduce_stages(tasks: list[str]) -> int:
    """Stages `robograsp reproduce` records per its plan: collect, (detector, label),
    train and eval of both models, per task."""
    from robograsp.evaluation.reproduce_plan import MODELS, uses_detector

    return sum(1 + (2 if uses_detector(t) else 0) + 2 * len(MODELS) for t in tasks)


def reproduce_progress(out: Path, tasks: list[str]) -> float:
    done = len(list((out / "stages").glob("*.json"))) if (out / "stages").is_dir() else 0
    return min(1.0, done / max(1, reproduce_stages(tasks)))


def loss_curve(metrics: Path) -> tuple[list[float], list[float]]:
    """(steps, losses) of a train run's metrics.jsonl."""
    rows = [r for r in read_jsonl(metrics) if "step" in r and "loss" in r]
    return [float(r["step"]) for r in rows], [float(r["loss"]) for r in rows]
