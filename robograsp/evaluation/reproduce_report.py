"""results.csv, results.md and the TSR / GSR charts of `robograsp reproduce`, in the layout
of the paper's Table 1 and its comparison figures, with the paper's numbers beside ours."""

from __future__ import annotations

import csv
import json
from dataclasses import asdict
from pathlib import Path

import numpy as np

from robograsp.evaluation.reproduce_plan import (MODEL_LABEL, MODELS, PAPER_TABLE1,
                                                 ReproducePreset)
from robograsp.tasks.registry import get_task

CSV_COLUMNS = ("Task", "Target", "Demos", "Positions", "Grasp strategy", "Model", "TSR", "GSR",
               "Paper TSR", "Paper GSR", "Rollouts", "Attempts")
TASK_LABEL = {"pick_big": "PickBig", "pick_cup": "PickCup", "pick_goods": "PickGoods"}


def _rows(out: Path, tasks: tuple[str, ...], stages: dict) -> list[dict[str, object]]:
    rows = []
    for task in tasks:
        spec = get_task(task)
        demos = (stages.get(f"collect/{task}") or {}).get("episodes", {})
        reports = {}
        for model in MODELS:
            path = out / "eval" / task / f"{model}.json"
            reports[model] = json.loads(path.read_text()) if path.exists() else None
        for target in spec.targets:
            for model in MODELS:
                report = reports[model]
                per = (report or {}).get("per_target", {}).get(target.name, {})
                paper = PAPER_TABLE1.get(target.name, {}).get(model)
                rows.append({
                    "Task": TASK_LABEL[task], "Target": target.name,
                    "Demos": demos.get(target.name, {}).get("episodes", ""),
                    "Positions": len(target.layouts),
                    "Grasp strategy": spec.object(target.name).strategy.capitalize(),
                    "Model": MODEL_LABEL[model],
                    "TSR": round(per["tsr"], 1) if per else "",
                    "GSR": round(per["gsr"], 1) if per else "",
                    "Paper TSR": paper[0] if paper else "", "Paper GSR": paper[1] if paper else "",
                    "Rollouts": per.get("episodes", ""), "Attempts": per.get("attempts", "")})
    return rows


def _task_means(rows: list[dict], key: str) -> dict[str, dict[str, float]]:
    means: dict[str, dict[str, float]] = {}
    for task in dict.fromkeys(r["Task"] for r in rows):
        for model in MODEL_LABEL.values():
            vals = [float(r[key]) for r in rows
                    if r["Task"] == task and r["Model"] == model and r[key] != ""]
            if vals:
                means.setdefault(task, {})[model] = float(np.mean(vals))
    return means


def _chart(rows: list[dict], metric: str, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ours, paper = _task_means(rows, metric), _task_means(rows, f"Paper {metric}")
    tasks = list(ours)
    x = np.arange(len(tasks))
    fig, ax = plt.subplots(figsize=(6.4, 3.6), dpi=120)
    colours = {"DP": "#8c8c8c", "RoboGrasp": "#d62728"}
    width = 0.2
    for i, model in enumerate(("DP", "RoboGrasp")):
        vals = [ours[t].get(model, 0.0) for t in tasks]
        bars = ax.bar(x + (i - 1.5) * width, vals, width, color=colours[model],
                      label=f"{model} (twin)")
        ax.bar_label(bars, fmt="%.0f", fontsize=7)
        ref = [paper.get(t, {}).get(model, np.nan) for t in tasks]
        ax.bar(x + (i + 0.5) * width, ref, width, color="white", edgecolor=colours[model],
               hatch="//", label=f"{model} (paper, real robot)")
    ax.set_xticks(x, tasks)
    ax.set_ylim(0, 135)
    ax.set_yticks(range(0, 101, 20))
    ax.set_ylabel(f"mean {metric} over targets [%]")
    ax.set_title(f"{metric}: DP vs RoboGrasp")
    ax.legend(fontsize=7, loc="upper center", ncol=2, frameon=False)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def write_report(out: Path, preset: ReproducePreset, tasks: tuple[str, ...], stages: dict,
                 total_wall_s: float) -> Path:
    rows = _rows(out, tasks, stages)
    with open(out / "results.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=CSV_COLUMNS)
        writer.writeheader()
        writer.writerows(rows)
    for metric in ("TSR", "GSR"):
        _chart(rows, metric, out / f"{metric.lower()}.png")
    timing = {k: round(float(v["wall_s"]), 1) for k, v in stages.items()
              if isinstance(v, dict) and "wall_s" in v}
    lines = [f"# RoboGrasp reproduction in the twin (preset `{preset.name}`)", "",
             "TSR = task success (target lifted >= 10 cm, held >= 1 s); GSR = successful "
             "grasps / grasp attempts (both pads on the designated grasp region). Rates in "
             "percent. `Paper` columns: the paper's Table 1 (real robot), for comparison.", "",
             "| " + " | ".join(CSV_COLUMNS) + " |",
             "|" + "|".join("---" for _ in CSV_COLUMNS) + "|"]
    lines += ["| " + " | ".join(str(r[c]) for c in CSV_COLUMNS) + " |" for r in rows]
    lines += ["", "## Mean over targets", "",
              "| Task | DP TSR | RoboGrasp TSR | DP GSR | RoboGrasp GSR |", "|---|---|---|---|---|"]
    tsr, gsr = _task_means(rows, "TSR"), _task_means(rows, "GSR")
    for task in tsr:
        lines.append(f"| {task} | {tsr[task].get('DP', float('nan')):.1f} | "
                     f"{tsr[task].get('RoboGrasp', float('nan')):.1f} | "
                     f"{gsr[task].get('DP', float('nan')):.1f} | "
                     f"{gsr[task].get('RoboGrasp', float('nan')):.1f} |")
    lines += ["", "![TSR](tsr.png) ![GSR](gsr.png)", "",
              "## Configuration", "", "```json", json.dumps(asdict(preset), indent=2), "```",
              "", "Seeds: demos collected with seed 1000*1 + target index; every model is "
              "evaluated on the same placements (seed 1000).", "",
              f"## Wall-clock time per stage (total {total_wall_s / 60:.1f} min this run; "
              "stages skipped on resume keep their first time)", "",
              "| Stage | s |", "|---|---|"]
    lines += [f"| {k} | {v} |" for k, v in timing.items()]
    (out / "results.md").write_text("\n".join(lines) + "\n")
    (out / "stages.json").write_text(json.dumps(stages, indent=2, default=str))
    return out / "results.md"
