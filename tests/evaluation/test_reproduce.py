"""`robograsp reproduce --preset quick`: every stage runs for real, the report has the
paper's layout, and a rerun resumes instead of redoing work."""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import pytest

from robograsp.evaluation.reproduce import Pipeline
from robograsp.evaluation.reproduce_plan import (PRESETS, TASKS, demos_for, eval_episodes_for,
                                                 get_preset, uses_detector)
from robograsp.evaluation.reproduce_report import TASK_LABEL
from robograsp.tasks.registry import get_task

REPO = Path(__file__).resolve().parents[2]


def _reproduce(out: Path, *extra: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "robograsp.cli", "reproduce", "--preset", "quick", "--out",
         str(out), *extra], capture_output=True, text=True, timeout=1200,
        env={**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(REPO)})


def test_demo_counts_follow_the_papers_proportions() -> None:
    cpu = PRESETS["cpu"]
    cup = {t.name: demos_for(t, cpu) for t in get_task("pick_cup").targets}
    assert cup == {"grey_mug": 10, "blue_plastic_cup": 10, "red_paper_cup": 10,
                   "blue_plastic_cup_fewshot": 2, "green_mug": 1}
    assert demos_for(get_task("pick_big").targets[0], cpu) == 60
    assert demos_for(get_task("pick_big").targets[0], PRESETS["paper"]) == 600
    # Every position gets demos, however small the scale.
    quick = PRESETS["quick"]
    for task in ("pick_big", "pick_cup", "pick_goods"):
        for t in get_task(task).targets:
            assert demos_for(t, quick) >= len(t.layouts)
    # The honest protocol at `cpu`: >= 2 training seeds, >= 20 held-out rollouts per target
    # and model once the seeds are pooled, and every layout of a target met on `seen`.
    assert cpu.train_seeds >= 2
    assert cpu.train_seeds * eval_episodes_for("held-out", cpu) >= 20
    most_layouts = max(len(t.layouts) for task in ("pick_big", "pick_cup", "pick_goods")
                       for t in get_task(task).targets if len(t.layouts) <= 4)
    assert eval_episodes_for("seen", cpu) >= most_layouts


@pytest.mark.slow
def test_quick_reproduction_end_to_end_and_resume(tmp_path: Path) -> None:
    out = tmp_path / "repro"
    # PickBig only: the detector path. The prompted path (no detector, the drawn prompt
    # box) is the same `robograsp eval` that tests/evaluation/test_eval.py runs on
    # PickGoods; `uses_detector` decides which a task takes (checked below).
    tasks = ("--tasks", "pick_big")
    first = _reproduce(out, *tasks)
    assert first.returncode == 0, first.stderr[-3000:]
    with open(out / "results.csv") as f:
        rows = list(csv.DictReader(f))
    assert list(rows[0]) == ["Task", "Target", "Demos", "Positions", "Grasp strategy",
                             "Model", "Placements", "Rollouts", "TSR", "TSR CI95 low",
                             "TSR CI95 high", "p vs DP", "GSR", "Attempts",
                             "Attempts per rollout", "Wrong-object lifts", "Box rate",
                             "Train seeds", "Paper TSR", "Paper GSR"]
    # Every rate with its interval; a p-value on RoboGrasp rows only, in [0, 1].
    for r in rows:
        assert float(r["TSR CI95 low"]) <= float(r["TSR"]) <= float(r["TSR CI95 high"])
        assert (r["p vs DP"] == "") == (r["Model"] == "DP")
        assert r["Model"] == "DP" or 0.0 <= float(r["p vs DP"]) <= 1.0
    # PickBig's one target for DP and RoboGrasp, on both splits; each row pools the quick
    # preset's 2 training seeds (1 rollout per seed).
    assert len(rows) == 4
    assert {r["Model"] for r in rows} == {"DP", "RoboGrasp"}
    assert {r["Placements"] for r in rows} == {"seen", "held-out"}
    assert {r["Train seeds"] for r in rows} == {"2"} and {r["Rollouts"] for r in rows} == {"2"}
    big = [r for r in rows if r["Target"] == "big_block" and r["Placements"] == "held-out"]
    assert [r["Paper TSR"] for r in big] == ["67.5", "97.5"]
    assert all(0.0 <= float(r["TSR"]) <= 100.0 for r in rows)
    # Two seeds trained two different policies from the same data.
    runs = out / "policies" / "pick_big" / "dp"
    assert (runs / "seed0").is_dir() and (runs / "seed1").is_dir()
    assert json.loads((runs / "seed1" / "config.json").read_text())["train_config"]["seed"] == 1
    for chart in ("tsr.png", "gsr.png"):
        assert (out / chart).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    md = (out / "results.md").read_text()
    assert "| PickBig | big_block |" in md and "Wall-clock" in md
    assert "## Pooled over targets" in md and "| PickBig | held-out |" in md
    # The detector ran and labelled PickBig's frames; the prompted tasks need none.
    assert (out / "stages" / "detector__pick_big.json").exists()
    assert [t for t in TASKS if not uses_detector(t)] == ["pick_goods", "pick_goods_shuffled"]
    rg = json.loads((out / "eval" / "pick_big" / "robograsp_seed0_held-out.json").read_text())
    assert rg["box_source"] == "detector" and rg["placements"] == "held-out"
    dp = json.loads((out / "eval" / "pick_big" / "dp_seed1_seen.json").read_text())
    assert dp["box_source"] == "none" and dp["seed"] == 1001
    # DP and RoboGrasp of one seed met the same placements; the two seeds different ones.
    def placements(model: str, seed: int) -> list:
        path = out / "eval" / "pick_big" / f"{model}_seed{seed}_held-out.json"
        return [r["positions"] for r in json.loads(path.read_text())["rollouts"]]
    assert placements("dp", 0) == placements("robograsp", 0) != placements("dp", 1)

    # Resume: with one evaluation lost, only that evaluation runs again.
    records = {p.name: p.read_text() for p in (out / "stages").glob("*.json")}
    (out / "eval" / "pick_big" / "dp_seed0_held-out.json").unlink()
    second = _reproduce(out, *tasks)
    assert second.returncode == 0, second.stderr[-3000:]
    started = [ln for ln in second.stderr.splitlines() if ln.endswith("...")]
    assert started == ["[reproduce] eval/pick_big/dp/seed0/held-out ..."]
    for name, text in records.items():
        if name != "eval__pick_big__dp__seed0__held-out.json":
            assert (out / "stages" / name).read_text() == text
    # Resumed with another setting, its finished stages would mix two pipelines: refused.
    changed = _reproduce(out, *tasks, "--box-angle")
    assert changed.returncode == 2 and "box_angle: False -> True" in changed.stderr, \
        changed.stderr[-2000:]


def test_box_angle_reads_the_angle_on_wrist_yaw_tasks_only(tmp_path: Path) -> None:
    """`reproduce --box-angle`: RoboGrasp trains with --box-angle where the wrist turns
    (its detector then exports oriented labels), DP never, a top-down task never."""
    preset = replace(get_preset("quick"), box_angle=True)
    pipe = Pipeline(tmp_path / "r", preset, ("pick_cup_yaw", "pick_big"), log=lambda _: None)
    assert preset.reads_angle("pick_cup_yaw") and not preset.reads_angle("pick_big")
    assert "--box-angle" in pipe.train_args("pick_cup_yaw", "robograsp", 0)
    assert "--box-angle" not in pipe.train_args("pick_cup_yaw", "dp", 0)
    assert "--box-angle" not in pipe.train_args("pick_big", "robograsp", 0)
    assert not get_preset("cpu").reads_angle("pick_cup_yaw")  # off unless asked for


def test_box_grasp_type_is_read_by_robograsp_only(tmp_path: Path) -> None:
    """`reproduce --box-grasp-type`: RoboGrasp trains with --box-grasp-type on every task,
    DP never; and a folder started without it is not resumed with it."""
    from robograsp.errors import ConfigError

    preset = replace(get_preset("quick"), box_grasp_type=True)
    pipe = Pipeline(tmp_path / "r", preset, ("pick_cup", "pick_big"), log=lambda _: None)
    for task in ("pick_cup", "pick_big"):
        assert "--box-grasp-type" in pipe.train_args(task, "robograsp", 0)
        assert "--box-grasp-type" not in pipe.train_args(task, "dp", 0)
    assert "--box-grasp-type" not in Pipeline(
        tmp_path / "plain", get_preset("quick"), ("pick_cup",),
        log=lambda _: None).train_args("pick_cup", "robograsp", 0)
    with pytest.raises(ConfigError, match="box_grasp_type: False -> True"):
        Pipeline(tmp_path / "plain", preset, ("pick_cup",), log=lambda _: None)


def test_policy_steps_reach_every_training_and_guard_the_folder(tmp_path: Path) -> None:
    """`reproduce --policy-steps 3000`: both models train that long, and a folder started
    at the preset's 1000 is not resumed at 3000 (its finished runs would be reused)."""
    from robograsp.errors import ConfigError

    longer = replace(get_preset("cpu"), policy_steps=3000)
    pipe = Pipeline(tmp_path / "long", longer, ("pick_goods_shuffled",), log=lambda _: None)
    for model in ("dp", "robograsp"):
        args = pipe.train_args("pick_goods_shuffled", model, 0)
        assert args[args.index("--steps") + 1] == "3000"
    Pipeline(tmp_path / "plain", get_preset("cpu"), ("pick_goods_shuffled",),
             log=lambda _: None)
    with pytest.raises(ConfigError, match="policy_steps: 1000 -> 3000"):
        Pipeline(tmp_path / "plain", longer, ("pick_goods_shuffled",), log=lambda _: None)
    bad = subprocess.run([sys.executable, "-m", "robograsp.cli", "reproduce", "--out",
                          str(tmp_path / "x"), "--policy-steps", "0"], capture_output=True,
                         text=True, timeout=60, env={**os.environ, "PYTHONPATH": str(REPO)})
    assert bad.returncode == 2 and "--policy-steps must be >= 1, got 0" in bad.stderr


def test_box_guidance_reaches_robograsp_rollouts_only_and_guards_the_folder(
        tmp_path: Path) -> None:
    """`reproduce --box-guidance 2`: RoboGrasp's evaluations sample with it, DP's never;
    a folder started at 1 is not resumed at 2, and one started before the setting existed
    (no `box_guidance` in its preset.json) resumes at the default 1 only."""
    from robograsp.errors import ConfigError

    guided = replace(get_preset("cpu"), box_guidance=2.0)
    pipe = Pipeline(tmp_path / "g", guided, ("pick_big",), log=lambda _: None)
    for split in ("seen", "held-out"):
        args = pipe.eval_args("pick_big", "robograsp", 1, split, {"weights": "best.pt"})
        assert args[args.index("--box-guidance") + 1] == "2.0"
        assert args[args.index("--seed") + 1] == "1001" and "--detector" in args
        assert "--box-guidance" not in pipe.eval_args("pick_big", "dp", 1, split, None)
    plain = Pipeline(tmp_path / "plain", get_preset("cpu"), ("pick_big",), log=lambda _: None)
    assert "--box-guidance" not in plain.eval_args("pick_big", "robograsp", 0, "seen", None)
    with pytest.raises(ConfigError, match="box_guidance: 1.0 -> 2.0"):
        Pipeline(tmp_path / "plain", guided, ("pick_big",), log=lambda _: None)

    old = tmp_path / "old"
    Pipeline(old, get_preset("cpu"), ("pick_big",), log=lambda _: None)
    record = json.loads((old / "preset.json").read_text())
    del record["box_guidance"]
    (old / "preset.json").write_text(json.dumps(record))
    Pipeline(old, get_preset("cpu"), ("pick_big",), log=lambda _: None)  # resumes
    with pytest.raises(ConfigError, match="box_guidance: 1.0 -> 2.0"):
        Pipeline(old, guided, ("pick_big",), log=lambda _: None)

    for bad in ("-1", "nan"):
        run = subprocess.run([sys.executable, "-m", "robograsp.cli", "reproduce", "--out",
                              str(tmp_path / "x"), "--box-guidance", bad],
                             capture_output=True, text=True, timeout=60,
                             env={**os.environ, "PYTHONPATH": str(REPO)})
        assert run.returncode == 2 and "box guidance must be a number >= 0" in run.stderr, \
            run.stderr[-1000:]
        assert not (tmp_path / "x").exists()


def test_every_task_reproduce_runs_has_a_row_label_in_the_report() -> None:
    """The report names each task's rows; a task without a label would end a whole
    reproduction in a KeyError after its last evaluation."""
    assert set(TASKS) <= set(TASK_LABEL), sorted(set(TASKS) - set(TASK_LABEL))
