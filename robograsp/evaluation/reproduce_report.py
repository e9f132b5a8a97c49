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

from robograsp.evaluation.reproduce_plan import MODEL_LABEL, MODELS, ReproducePreset, paper_numbers
from robograsp.evaluation.stats import fisher_exact, wilson
from robograsp.tasks.registry import get_task
from robograsp.tasks.spec import PLACEMENT_SPLITS

CSV_COLUMNS = ("Task", "Target", "Demos", "Positions", "Grasp strategy", "Model",
               "Placements", "Rollouts", "TSR", "TSR CI95 low", "TSR CI95 high", "p vs DP",
               "GSR", "Attempts", "Attempts per rollout", "Wrong-object lifts",
               "Box rate", "Train seeds", "Paper TSR", "Paper GSR")
TASK_LABEL = {"pick_big": "PickBig", "pick_cup": "PickCup", "pick_goods": "PickGoods",
              "pick_big_confusers": "PickBig-confusers",
              "pick_goods_shuffled": "PickGoods-shuffled", "pick_cup_yaw": "PickCup-yaw"}
_COUNTS = ("episodes", "successes", "attempts", "grasp_successes", "wrong_object_lifts")


def _pooled_reports(out: Path, task: str, model: str, split: str) -> tuple[dict, int]:
    """target -> counts summed over the training seeds' eval reports, and how many seeds
    had a report. Box rate: detector steps with a box / steps, over all seeds."""
    per: dict[str, dict[str, float]] = {}
    seeds = 0
    for path in sorted((out / "eval" / task).glob(f"{model}_seed*_{split}.json")):
        seeds += 1
        for target, r in json.loads(path.read_text()).get("per_target", {}).items():
            acc = per.setdefault(target, {k: 0 for k in _COUNTS} | {"box_steps": 0.0,
                                                                       "box_rolls": 0})
            for k in _COUNTS:
                acc[k] += r.get(k, 0)
            if r.get("detection_rate") is not None:
                acc["box_steps"] += r["detection_rate"] * r["episodes"]
                acc["box_rolls"] += r["episodes"]
    return per, seeds


def _rows(out: Path, tasks: tuple[str, ...], stages: dict) -> list[dict[str, object]]:
    rows = []
    for task in tasks:
        spec = get_task(task)
        demos = (stages.get(f"collect/{task}") or {}).get("episodes", {})
        for split in PLACEMENT_SPLITS:
            reports = {m: _pooled_reports(out, task, m, split) for m in MODELS}
            for target in spec.targets:
                for model in MODELS:
                    per_target, seeds = reports[model]
                    per = per_target.get(target.name)
                    paper = paper_numbers(task, target.name, model)
                    row: dict[str, object] = {c: "" for c in CSV_COLUMNS}
                    row.update({
                        "Task": TASK_LABEL[task], "Target": target.name,
                        "Demos": demos.get(target.name, {}).get("episodes", ""),
                        "Positions": len(target.layouts),
                        "Grasp strategy": spec.object(target.name).strategy.capitalize(),
                        "Model": MODEL_LABEL[model], "Placements": split,
                        "Train seeds": seeds,
                        "Paper TSR": paper[0] if paper else "",
                        "Paper GSR": paper[1] if paper else ""})
                    if per and per["episodes"]:
                        n, k = int(per["episodes"]), int(per["successes"])
                        low, high = wilson(k, n)
                        row.update({
                            "Rollouts": n, "Successes": k, "TSR": round(100 * k / n, 1),
                            "TSR CI95 low": round(100 * low, 1),
                            "TSR CI95 high": round(100 * high, 1),
                            "GSR": round(100 * per["grasp_successes"] / per["attempts"], 1)
                            if per["attempts"] else 0.0,
                            "Attempts": int(per["attempts"]),
                            "Grasp successes": int(per["grasp_successes"]),
                            "Attempts per rollout": round(per["attempts"] / n, 2),
                            "Wrong-object lifts": int(per["wrong_object_lifts"]),
                            "Box rate": round(per["box_steps"] / per["box_rolls"], 3)
                            if per["box_rolls"] else ""})
                    base = reports[MODELS[0]][0].get(target.name)
                    if model != MODELS[0] and per and base and per["episodes"] \
                            and base["episodes"]:
                        row["p vs DP"] = round(fisher_exact(
                            int(per["successes"]), int(per["episodes"]),
                            int(base["successes"]), int(base["episodes"])), 4)
                    rows.append(row)
    return rows


def pooled(rows: list[dict], task: str, model: str, split: str,
           key: str = "Successes", total: str = "Rollouts") -> tuple[int, int] | None:
    """(sum of `key`, sum of `total`) of a model over a task's targets on one placement
    split: (successes, rollouts) for TSR, (grasp successes, attempts) for GSR."""
    picked = [r for r in rows if r["Task"] == task and r["Model"] == model
              and r["Placements"] == split and r.get(key) is not None]
    if not picked:
        return None
    return sum(int(r[key]) for r in picked), sum(int(r[total]) for r in picked)


def _paper_mean(rows: list[dict], task: str, model: str, metric: str) -> float:
    """The paper reports per-target rates; its task figure is their plain mean."""
    vals = {r["Target"]: float(r[f"Paper {metric}"]) for r in rows
            if r["Task"] == task and r["Model"] == model and r[f"Paper {metric}"] != ""}
    return float(np.mean(list(vals.values()))) if vals else float("nan")


def _chart(rows: list[dict], metric: str, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    key, total = ("Successes", "Rollouts") if metric == "TSR" else \
        ("Grasp successes", "Attempts")
    tasks = list(dict.fromkeys(r["Task"] for r in rows))
    groups = [(t, s) for t in tasks for s in PLACEMENT_SPLITS]
    x = np.arange(len(groups))
    fig, ax = plt.subplots(figsize=(8.0, 3.8), dpi=120)
    colours = {"DP": "#8c8c8c", "RoboGrasp": "#d62728"}
    width = 0.2
    for i, model in enumerate(("DP", "RoboGrasp")):
        vals, lo, hi = [], [], []
        for task, split in groups:
            c = pooled(rows, task, model, split, key, total)
            if c is None or c[1] == 0:
                vals.append(0.0), lo.append(0.0), hi.append(0.0)
                continue
            low, high = wilson(*c)
            v = 100 * c[0] / c[1]
            vals.append(v), lo.append(v - 100 * low), hi.append(100 * high - v)
        bars = ax.bar(x + (i - 1.5) * width, vals, width, color=colours[model],
                      yerr=np.array([lo, hi]), capsize=2, label=f"{model} (twin)")
        ax.bar_label(bars, fmt="%.0f", fontsize=7)
        ref = [_paper_mean(rows, t, model, metric) for t, _ in groups]
        if not np.isnan(ref).all():  # the variants have no paper row: no empty legend
            ax.bar(x + (i + 0.5) * width, ref, width, color="white",
                   edgecolor=colours[model], hatch="//",
                   label=f"{model} (paper, real robot, mean over targets)")
    ax.set_xticks(x, [f"{t}\n{s}" for t, s in groups], fontsize=8)
    ax.set_ylim(0, 135)
    ax.set_yticks(range(0, 101, 20))
    ax.set_ylabel(f"{metric} [%], pooled (95 % CI)")
    ax.set_title(f"{metric}: DP vs RoboGrasp, pooled over "
                 f"{'rollouts' if metric == 'TSR' else 'grasp attempts'} and training seeds")
    ax.legend(fontsize=7, loc="upper center", ncol=2, frameon=False)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def _pooled_cell(c: tuple[int, int] | None) -> str:
    if c is None or c[1] == 0:
        return "–"
    low, high = wilson(*c)
    return f"{100 * c[0] / c[1]:.1f} ({100 * low:.0f}–{100 * high:.0f}), {c[0]}/{c[1]}"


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
             "grasps / grasp attempts, an attempt being one closure of the fingers onto "
             "something or onto nothing, a success the target held on its grasp region, "
             "lifted and not dropped (robograsp/tasks/metrics.py). Rates in percent, pooled "
             "over training seeds. Placements `seen`: the paper's layouts with fresh jitter; "
             "`held-out`: layouts shifted into regions no demo used. `Paper` columns: the "
             "paper's Table 1 (real robot), for comparison.", "",
             "| " + " | ".join(CSV_COLUMNS) + " |",
             "|" + "|".join("---" for _ in CSV_COLUMNS) + "|"]
    lines += ["| " + " | ".join(str(r[c]) for c in CSV_COLUMNS) + " |" for r in rows]
    lines += ["", "## Pooled over targets", "",
              "TSR = successes / rollouts over the task's targets, GSR = grasp successes / "
              "attempts, each with its Wilson 95 % interval; p: two-sided Fisher exact test "
              "of RoboGrasp's TSR against DP's.", "",
              "| Task | Placements | DP TSR (95 % CI), k/n | RoboGrasp TSR (95 % CI), k/n | p "
              "| DP GSR | RoboGrasp GSR |",
              "|---|---|---|---|---|---|---|"]
    for task in dict.fromkeys(r["Task"] for r in rows):
        for split in PLACEMENT_SPLITS:
            dp, rg = (pooled(rows, task, m, split) for m in ("DP", "RoboGrasp"))
            g_dp, g_rg = (pooled(rows, task, m, split, "Grasp successes", "Attempts")
                          for m in ("DP", "RoboGrasp"))
            p = f"{fisher_exact(rg[0], rg[1], dp[0], dp[1]):.3g}" \
                if dp and rg and dp[1] and rg[1] else "–"
            lines.append(f"| {task} | {split} | {_pooled_cell(dp)} | {_pooled_cell(rg)} | {p} "
                         f"| {_pooled_cell(g_dp)} | {_pooled_cell(g_rg)} |")
    lines += ["", "![TSR](tsr.png) ![GSR](gsr.png)", "",
              "## Configuration", "", "```json", json.dumps(asdict(preset), indent=2), "```",
              "", "Seeds: demos collected with seed 1000 + target index from the `demo` "
              "placement stream; the runs of training seed k are evaluated with seed 1000 + k "
              "of the `eval` (seen) and `held-out` streams, DP and RoboGrasp on the same "
              "placements, none of them a demo's (robograsp/tasks/seeding.py).", "",
              f"## Wall-clock time per stage (total {total_wall_s / 60:.1f} min this run; "
              "stages skipped on resume keep their first time)", "",
              "| Stage | s |", "|---|---|"]
    lines += [f"| {k} | {v} |" for k, v in timing.items()]
    (out / "results.md").write_text("\n".join(lines) + "\n")
    (out / "stages.json").write_text(json.dumps(stages, indent=2, default=str))
    return out / "results.md"
