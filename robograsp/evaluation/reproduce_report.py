"""results.csv, results.md and the TSR / GSR charts of `robograsp reproduce`, in the layout
of the paper's Table 1 and its comparison figures, with the paper's numbers beside ours.

Every TSR carries its rollouts n and a Wilson 95 % interval, and every RoboGrasp row a
two-sided Fisher exact test against DP on the same placements (`p vs DP`); task means are
pooled over rollouts (successes / rollouts), not means of per-target rates."""

from __future__ import annotations

import csv
import json
from dataclasses import asdict
from pathlib import Path

import numpy as np

from robograsp.evaluation.reproduce_plan import (MODEL_LABEL, MODELS, PAPER_TABLE1,
                                                 ReproducePreset)
from robograsp.evaluation.stats import fisher_exact, wilson
from robograsp.tasks.registry import get_task

CSV_COLUMNS = ("Task", "Target", "Demos", "Positions", "Grasp strategy", "Model",
               "Placements", "Rollouts", "TSR", "TSR CI95 low", "TSR CI95 high", "p vs DP",
               "GSR", "Attempts", "Train seeds", "Paper TSR", "Paper GSR")
# Every evaluation placement is a paper layout with fresh jitter from the `eval` stream
# (robograsp/tasks/seeding.py), never a demo's own: "seen" layouts, not held-out regions.
PLACEMENTS = "seen"
TRAIN_SEEDS = 1  # one training run per model and task in this pipeline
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
            per_model = {m: (reports[m] or {}).get("per_target", {}).get(target.name, {})
                         for m in MODELS}
            for model in MODELS:
                per = per_model[model]
                paper = PAPER_TABLE1.get(target.name, {}).get(model)
                row: dict[str, object] = {c: "" for c in CSV_COLUMNS}
                row.update({
                    "Task": TASK_LABEL[task], "Target": target.name,
                    "Demos": demos.get(target.name, {}).get("episodes", ""),
                    "Positions": len(target.layouts),
                    "Grasp strategy": spec.object(target.name).strategy.capitalize(),
                    "Model": MODEL_LABEL[model], "Placements": PLACEMENTS,
                    "Train seeds": TRAIN_SEEDS,
                    "Paper TSR": paper[0] if paper else "", "Paper GSR": paper[1] if paper else "",
                    "Rollouts": per.get("episodes", ""), "Attempts": per.get("attempts", ""),
                    "Successes": per.get("successes")})
                if per:
                    low, high = wilson(per["successes"], per["episodes"])
                    row.update({"TSR": round(per["tsr"], 1), "GSR": round(per["gsr"], 1),
                                "TSR CI95 low": round(100 * low, 1),
                                "TSR CI95 high": round(100 * high, 1)})
                base = per_model[MODELS[0]]
                if model != MODELS[0] and per and base:
                    row["p vs DP"] = round(fisher_exact(per["successes"], per["episodes"],
                                                        base["successes"], base["episodes"]), 4)
                rows.append(row)
    return rows


def pooled(rows: list[dict], task: str, model: str) -> tuple[int, int] | None:
    """(successes, rollouts) of a model over a task's targets, or None without data."""
    picked = [r for r in rows if r["Task"] == task and r["Model"] == model
              and r.get("Successes") is not None]
    if not picked:
        return None
    return (sum(int(r["Successes"]) for r in picked), sum(int(r["Rollouts"]) for r in picked))


def _task_means(rows: list[dict], key: str) -> dict[str, dict[str, float]]:
    means: dict[str, dict[str, float]] = {}
    for task in dict.fromkeys(r["Task"] for r in rows):
        for model in MODEL_LABEL.values():
            vals = [float(r[key]) for r in rows
                    if r["Task"] == task and r["Model"] == model and r[key] != ""]
            if vals:
                means.setdefault(task, {})[model] = float(np.mean(vals))
    return means


def _pooled_tsr(rows: list[dict]) -> dict[str, dict[str, tuple[float, float, float]]]:
    """task -> model -> (TSR, CI low, CI high) in percent, pooled over targets."""
    out: dict[str, dict[str, tuple[float, float, float]]] = {}
    for task in dict.fromkeys(r["Task"] for r in rows):
        for model in MODEL_LABEL.values():
            counts = pooled(rows, task, model)
            if counts is not None and counts[1] > 0:
                low, high = wilson(*counts)
                out.setdefault(task, {})[model] = (100 * counts[0] / counts[1], 100 * low,
                                                   100 * high)
    return out


def _chart(rows: list[dict], metric: str, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ours, paper = _task_means(rows, metric), _task_means(rows, f"Paper {metric}")
    tsr = _pooled_tsr(rows)
    tasks = list(ours)
    x = np.arange(len(tasks))
    fig, ax = plt.subplots(figsize=(6.4, 3.6), dpi=120)
    colours = {"DP": "#8c8c8c", "RoboGrasp": "#d62728"}
    width = 0.2
    for i, model in enumerate(("DP", "RoboGrasp")):
        if metric == "TSR":  # pooled over rollouts, with Wilson 95 % error bars
            got = [tsr.get(t, {}).get(model, (0.0, 0.0, 0.0)) for t in tasks]
            vals = [g[0] for g in got]
            err = np.array([[g[0] - g[1] for g in got], [g[2] - g[0] for g in got]])
        else:
            vals, err = [ours[t].get(model, 0.0) for t in tasks], None
        bars = ax.bar(x + (i - 1.5) * width, vals, width, color=colours[model],
                      yerr=err, capsize=2, label=f"{model} (twin)")
        ax.bar_label(bars, fmt="%.0f", fontsize=7)
        ref = [paper.get(t, {}).get(model, np.nan) for t in tasks]
        ax.bar(x + (i + 0.5) * width, ref, width, color="white", edgecolor=colours[model],
               hatch="//", label=f"{model} (paper, real robot, mean over targets)")
    ax.set_xticks(x, tasks)
    ax.set_ylim(0, 135)
    ax.set_yticks(range(0, 101, 20))
    ax.set_ylabel(f"{metric} [%], pooled over rollouts (95 % CI)" if metric == "TSR"
                  else f"mean {metric} over targets [%]")
    ax.set_title(f"{metric}: DP vs RoboGrasp")
    ax.legend(fontsize=7, loc="upper center", ncol=2, frameon=False)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def write_report(out: Path, preset: ReproducePreset, tasks: tuple[str, ...], stages: dict,
                 total_wall_s: float) -> Path:
    rows = _rows(out, tasks, stages)
    with open(out / "results.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=CSV_COLUMNS, extrasaction="ignore")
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
    lines += ["", "## Pooled over targets", "",
              "TSR = successes / rollouts over the task's targets, with the Wilson 95 % "
              "interval; p: two-sided Fisher exact test, RoboGrasp against DP.", "",
              "| Task | DP TSR (95 % CI), n | RoboGrasp TSR (95 % CI), n | p |",
              "|---|---|---|---|"]
    for task in dict.fromkeys(r["Task"] for r in rows):
        cells = []
        counts = {m: pooled(rows, task, m) for m in MODEL_LABEL.values()}
        for model in ("DP", "RoboGrasp"):
            c = counts.get(model)
            if c is None or c[1] == 0:
                cells.append("–")
                continue
            low, high = wilson(*c)
            cells.append(f"{100 * c[0] / c[1]:.1f} ({100 * low:.0f}–{100 * high:.0f}), "
                         f"n={c[1]}")
        dp, rg = counts.get("DP"), counts.get("RoboGrasp")
        p = f"{fisher_exact(rg[0], rg[1], dp[0], dp[1]):.3g}" if dp and rg else "–"
        lines.append(f"| {task} | {cells[0]} | {cells[1]} | {p} |")
    lines += ["", "![TSR](tsr.png) ![GSR](gsr.png)", "",
              "## Configuration", "", "```json", json.dumps(asdict(preset), indent=2), "```",
              "", "Seeds: demos collected with seed 1000 + target index from the `demo` "
              "placement stream; every model is evaluated on the same placements (seed 1000 "
              "of the `eval` stream), none of them a demo's (robograsp/tasks/seeding.py).", "",
              f"## Wall-clock time per stage (total {total_wall_s / 60:.1f} min this run; "
              "stages skipped on resume keep their first time)", "",
              "| Stage | s |", "|---|---|"]
    lines += [f"| {k} | {v} |" for k, v in timing.items()]
    (out / "results.md").write_text("\n".join(lines) + "\n")
    (out / "stages.json").write_text(json.dumps(stages, indent=2, default=str))
    return out / "results.md"
