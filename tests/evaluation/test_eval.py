"""Closed-loop evaluation in the twin: the harness, seeds, reports, videos, faults."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import pytest

from robograsp.collect import CollectConfig, collect
from robograsp.control.ik import IKController
from robograsp.evaluation.evaluate import (EvalConfig, EvalResult, TargetReport, dump_json,
                                           evaluate, schedule)
from robograsp.evaluation.rollout import run_rollout
from robograsp.experts.scripted import ScriptedExpert
from robograsp.policies.config import PolicyConfig, preset
from robograsp.policies.policy import Policy, PolicyObservation
from robograsp.policies.train import train_policy
from robograsp.sim.robot_spec import load_robot_spec
from robograsp.sim.twin import Twin
from robograsp.tasks.registry import get_task

REPO = Path(__file__).resolve().parents[2]


class ExpertAsPolicy:
    """The scripted expert behind the Policy interface: if the rollout loop (rendering,
    history, chunking, action hold, monitors) is right, it scores what the expert scores."""

    def __init__(self, twin: Twin, chunk: int = 8, aim_at: str | None = None) -> None:
        self.twin, self.chunk, self.aim_at = twin, chunk, aim_at
        self.config = PolicyConfig(policy="dp")
        self.fps, self.kind = 10.0, "expert"
        self.action_layout = list(twin.task.action_layout)
        self.observed = 0

    def reset(self, seed: int | None = None) -> None:
        self.expert = ScriptedExpert(self.twin, self.aim_at or self.twin.target,
                                     np.random.default_rng(0), self.twin.ee_pose().pos)

    def observe(self, obs: PolicyObservation) -> None:
        assert set(obs.images) == {"front", "wrist"} and obs.images["front"].ndim == 3
        self.observed += 1

    def act(self, obs: PolicyObservation) -> np.ndarray:
        # One action per call, repeated: the loop calls act() again only when the queue
        # is empty, so a 1-long chunk makes the expert closed-loop.
        self.observe(obs)
        return self.expert.act(1.0 / self.fps).vector(self.action_layout)[None]


@pytest.mark.parametrize("task,target", [("pick_big", None), ("pick_cup", None),
                                         ("pick_cup_yaw", "grey_mug")])
def test_the_expert_through_the_rollout_loop_succeeds(task: str, target: str | None) -> None:
    """pick_cup_yaw: a mug turned away, grasped only if the rollout executes the yaw column."""
    robot = load_robot_spec("rg6")
    spec = get_task(task)
    target, placement = schedule(task, target, 1000, 1)
    if spec.turned:
        assert abs(placement.yaw(target)) > 0.9, placement
    with Twin(robot, spec, target, placement) as twin:
        actor = ExpertAsPolicy(twin)
        out = run_rollout(actor, twin, IKController(robot), fps=10.0,  # type: ignore[arg-type]
                          max_seconds=15.0)
    assert out.success and out.grasp_attempts == 1 and out.grasp_successes == 1
    assert out.steps == actor.observed and out.duration_s < 15.0


def test_a_policy_that_picks_the_wrong_block_scores_zero() -> None:
    """PickBig: lifting the small block perfectly is a failure, and so is every grasp."""
    robot = load_robot_spec("rg6")
    spec = get_task("pick_big")
    for i in range(2):
        target, placement = schedule("pick_big", None, 1000, i)
        with Twin(robot, spec, target, placement) as twin:
            start = twin.object_pose("small_block").pos.copy()
            actor = ExpertAsPolicy(twin, aim_at="small_block")
            out = run_rollout(actor, twin, IKController(robot),  # type: ignore[arg-type]
                              fps=10.0, max_seconds=8.0)
            lifted = twin.object_pose("small_block").pos[2] - start[2]
        assert lifted > 0.05  # it really picked the small one up
        assert not out.success and out.grasp_attempts == 1 and out.grasp_successes == 0


def test_tsr_gsr_arithmetic_on_synthetic_rollouts() -> None:
    report = TargetReport()
    # (success, attempts, grasp successes): a clean pick, a re-grasp, a miss, no attempt.
    for ok, attempts, grasps in ((True, 1, 1), (True, 2, 1), (False, 1, 0), (False, 0, 0)):
        report.episodes += 1
        report.successes += ok
        report.grasp_attempts += attempts
        report.grasp_successes += grasps
        report.durations.append(4.0)
    assert report.tsr == pytest.approx(50.0)
    assert report.gsr == pytest.approx(50.0)  # 2 successful grasps / 4 attempts
    assert TargetReport().tsr == 0.0 and TargetReport().gsr == 0.0
    result = EvalResult("ckpt", "dp", "pick_cup", 1000, "none",
                        {"a": report, "b": TargetReport(episodes=2, successes=2,
                                                        grasp_attempts=2, grasp_successes=2)})
    total = result.to_json()
    assert total["tsr"] == pytest.approx(100.0 * 4 / 6)
    assert total["gsr"] == pytest.approx(100.0 * 4 / 6)
    assert total["per_target"]["a"]["mean_time_s"] == pytest.approx(4.0)


def test_placements_depend_only_on_seed_and_index() -> None:
    a = [schedule("pick_cup", None, 1000, i) for i in range(6)]
    b = [schedule("pick_cup", None, 1000, i) for i in range(6)]
    c = [schedule("pick_cup", None, 1001, i) for i in range(6)]
    assert [(n, p.positions) for n, p in a] == [(n, p.positions) for n, p in b]
    assert [p.positions for _, p in a] != [p.positions for _, p in c]
    assert len({n for n, _ in a}) == len(get_task("pick_cup").target_names)


@pytest.fixture(scope="module")
def quick_runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("eval")
    collect(CollectConfig(task="pick_goods", episodes=4, out=root / "episodes", seed=5),
            progress=False)
    runs = {}
    for policy in ("dp", "robograsp"):
        p = preset("quick", policy)
        runs[policy] = train_policy([root / "episodes"], p.policy,
                                    replace(p.train, steps=4, num_threads=1), root / policy,
                                    progress=False).run_dir
    return runs


def test_eval_cli_reports_tsr_gsr_per_target_and_writes_videos(
        quick_runs: dict[str, Path], tmp_path: Path) -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "robograsp.cli", "eval", "--checkpoint",
         str(quick_runs["robograsp"]), "--task", "pick_goods", "--episodes", "2",
         "--max-seconds", "1.5", "--video", str(tmp_path / "videos"), "--json"],
        capture_output=True, text=True, timeout=600,
        env={**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(REPO)})
    assert proc.returncode == 0, proc.stderr[-2000:]
    report = json.loads(proc.stdout.strip().splitlines()[-1])
    assert {"tsr", "gsr", "per_target", "rollouts"} <= set(report)
    assert report["box_source"] == "prompt"  # PickGoods: RoboGrasp gets the prompt box
    assert len(report["per_target"]) == 2  # two rollouts, targets round-robin
    # The prompt is drawn as an operator drags one: around its target, not the true box.
    task = get_task("pick_goods")
    for rollout in report["rollouts"]:
        prompt = rollout["prompt"]
        assert prompt[0] == task.class_names.index(rollout["target"]) and prompt[5] == 1.0
    assert report["rollouts"][0]["prompt"] != report["rollouts"][1]["prompt"]
    for target in report["per_target"].values():
        assert {"tsr", "gsr", "attempts", "mean_time_s"} <= set(target)
        assert 0.0 <= target["tsr"] <= 100.0
    for rollout in report["rollouts"]:
        video = cv2.VideoCapture(rollout["video"])
        frames = int(video.get(cv2.CAP_PROP_FRAME_COUNT))
        video.release()
        assert frames == rollout["steps"] > 0


def test_models_meet_the_same_placements_and_a_crash_does_not_end_the_run(
        quick_runs: dict[str, Path], tmp_path: Path) -> None:
    cfg = EvalConfig(checkpoint=quick_runs["dp"], task="pick_goods", episodes=3,
                     max_seconds=0.5)
    dp = evaluate(cfg, progress=False)
    rg = evaluate(replace(cfg, checkpoint=quick_runs["robograsp"]), progress=False)
    assert [r["positions"] for r in dp.rollouts] == [r["positions"] for r in rg.rollouts]
    # So `robograsp compare` pairs their reports by placement; another seed it does not.
    from robograsp.evaluation.compare import Report, compare

    paths = {}
    for name, result in (("dp", dp), ("rg", rg), ("other", evaluate(
            replace(cfg, seed=cfg.seed + 1, episodes=1), progress=False))):
        dump_json(result, tmp_path / f"{name}.json")
        paths[name] = Report.load(tmp_path / f"{name}.json")
    assert compare(paths["dp"], paths["rg"]).paired
    assert not compare(paths["dp"], paths["other"]).paired

    class Flaky(Policy):
        resets = 0

        def reset(self, seed: int | None = None) -> None:
            super().reset(seed)
            Flaky.resets += 1
            if Flaky.resets == 3:  # the second rollout (the first reset is __init__'s)
                raise RuntimeError("camera cable pulled")

    from robograsp.policies import checkpoint
    flaky = Flaky(checkpoint.load(quick_runs["dp"]))
    result = evaluate(cfg, progress=False, policy=flaky)
    assert [("error" in r) for r in result.rollouts] == [False, True, False]
    assert "camera cable pulled" in result.rollouts[1]["error"]
    assert result.total().errors == 1 and result.total().episodes == 3


def test_a_detector_of_another_task_is_refused_before_any_rollout(
        quick_runs: dict[str, Path], tiny_detector: Path) -> None:
    from robograsp.errors import ConfigError

    cfg = EvalConfig(checkpoint=quick_runs["robograsp"], task="pick_cup", episodes=1,
                     detector=tiny_detector)  # trained on PickGoods' classes
    with pytest.raises(ConfigError, match="lack target"):
        evaluate(cfg, progress=False)


def test_a_top_down_policy_is_refused_on_a_wrist_yaw_task(quick_runs: dict[str, Path]) -> None:
    """A checkpoint that cannot turn the wrist would score turned mugs as if it tried."""
    from robograsp.errors import ConfigError

    cfg = EvalConfig(checkpoint=quick_runs["dp"], task="pick_cup_yaw", episodes=1)
    with pytest.raises(ConfigError, match=r"action layout \['x', 'y', 'z', 'gripper'\]; "
                                          r"task pick_cup_yaw is executed as"):
        evaluate(cfg, progress=False)


def test_the_gripper_rule_is_the_default_and_raw_is_the_models_command(
        quick_runs: dict[str, Path]) -> None:
    """Evaluation and the app load the same Policy: with the default latch, a gripper
    command above its close threshold is executed as fully closed, and `raw` leaves the
    model's prediction alone (robograsp/actions.py GripperLatch)."""
    rng = np.random.default_rng(3)
    latch = Policy.load(quick_runs["dp"], seed=3)
    raw = Policy.load(quick_runs["dp"], seed=3, gripper="raw")
    assert latch.gripper_mode == "latch" and raw.gripper_mode == "raw"
    seen_latched = False
    for _ in range(6):
        obs = PolicyObservation(
            {c: rng.integers(0, 255, (240, 320, 3), dtype=np.uint8)
             for c in latch.config.cameras},
            np.array([0.45, 0.0, 0.15, 0.0, 1.0, 0.0, 0.0]), float(rng.uniform()), None)
        a, b = latch.act(obs), raw.act(obs)
        np.testing.assert_allclose(a[:, :3], b[:, :3])  # the same model, the same draws
        for g_latch, g_raw in zip(a[:, 3], b[:, 3]):
            if g_raw > 0.75:
                assert g_latch == 1.0
            if g_latch == 1.0 and g_raw < 1.0:
                seen_latched = True
    raw_closes = int(np.sum(b[:, 3] > 0.75))
    assert seen_latched or raw_closes == 0
    with pytest.raises(Exception, match="gripper mode"):
        Policy.load(quick_runs["dp"], gripper="soft")
