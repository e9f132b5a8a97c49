"""Training on real recorded episodes: overfitting, exact resume, the Policy API, errors."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import h5py
import numpy as np
import pytest
import torch

from robograsp.data import schema
from robograsp.data.reader import EpisodeReader
from robograsp.errors import ConfigError, EpisodeError
from robograsp.policies import checkpoint
from robograsp.policies.config import preset
from robograsp.policies.dataset import DatasetError, PolicyDataset, find_episodes
from robograsp.policies.policy import Policy, PolicyObservation
from robograsp.policies.train import native_bf16, read_metrics, train_policy

REPO = Path(__file__).resolve().parents[2]


def _quick(policy: str = "robograsp", **train: object):
    p = preset("quick", policy)
    return p.policy, replace(p.train, num_threads=1, **train)


def test_dataset_windows_pad_at_the_episode_edges(pick_big_episodes: Path) -> None:
    cfg, _ = _quick()
    ds = PolicyDataset(find_episodes([pick_big_episodes]), cfg, progress=False)
    first = ds.episodes[0]
    n = len(first)
    assert len(ds) == sum(len(e) for e in ds.episodes)
    g = torch.Generator().manual_seed(0)
    batch = ds.batch([0, n - 1], g, train=False)
    assert batch["images"]["front"].shape == (2, 2, 3, *cfg.crop_size)
    start, end = batch["action"][0], batch["action"][1]
    # Step 0: the missing previous observation repeats the first; actions start at 0.
    assert torch.equal(batch["low_dim"][0, 0], batch["low_dim"][0, 1])
    want = ds.action_normalizer.normalize(torch.from_numpy(first.actions[:cfg.horizon - 1]))
    assert torch.allclose(start[1:], want)
    # Last step: the horizon runs past the end and repeats the final action.
    assert torch.allclose(end[1:], end[-1].expand_as(end[1:]))
    assert batch["action"].abs().max() <= 1.0 + 1e-6


def test_resume_continues_exactly(pick_big_episodes: Path, tmp_path: Path) -> None:
    cfg, tcfg = _quick(steps=12, checkpoint_every=6, log_every=3)
    straight = train_policy([pick_big_episodes], cfg, tcfg, tmp_path / "straight",
                            progress=False)
    half = train_policy([pick_big_episodes], cfg, replace(tcfg, steps=6), tmp_path / "resumed",
                        progress=False)
    assert half.steps == 6
    resumed = train_policy([pick_big_episodes], cfg, tcfg, tmp_path / "resumed", resume=True,
                           progress=False)
    assert resumed.steps == 12
    a = checkpoint.load(straight.checkpoint)
    b = checkpoint.load(resumed.checkpoint)
    for key in ("model", "ema"):
        sa = a[key] if key == "model" else a[key]["model"]
        sb = b[key] if key == "model" else b[key]["model"]
        assert sa.keys() == sb.keys()
        assert all(torch.equal(sa[k], sb[k]) for k in sa), key
    ma, mb = read_metrics(straight.run_dir), read_metrics(resumed.run_dir)
    assert [m["step"] for m in mb] == [3, 6, 9, 12]
    assert [m["loss"] for m in ma] == [m["loss"] for m in mb]
    assert (tmp_path / "straight" / "checkpoints" / "step_0000006.pt").exists()


def _replay(policy: Policy, folder: Path):
    """Each recorded step of the episodes in `folder` fed to `policy` (reset per episode):
    yields (the chunk it plans, the action the expert recorded at that step)."""
    for path in find_episodes([folder]):
        with EpisodeReader(path) as ep:
            ee, grip = ep.array(schema.EE_POSE), ep.array(schema.GRIPPER)
            box, action = ep.array(schema.GRASP_BOX), ep.array(schema.ACTION)
            policy.reset()
            for t in range(len(ep)):
                yield policy.act(PolicyObservation(
                    {c: ep.image(c, t) for c in ep.camera_names}, ee[t], float(grip[t, 0]),
                    box[t])), action[t]


@pytest.mark.slow
def test_overfitting_two_demos_reproduces_their_actions(two_demo_policy) -> None:
    """A policy trained on two demonstrations (block left / block right) must reach a low
    loss and, fed the recorded observations, command what the expert commanded: it reads
    the images (the two episodes start from the same pose) and the gripper timing."""
    cfg = two_demo_policy["config"]
    losses = [m["loss"] for m in read_metrics(two_demo_policy["run_dir"])]
    assert losses[-1] < 0.1 * losses[0], losses
    policy = Policy.load(two_demo_policy["checkpoint"])
    pos_err, grip_ok, side_ok = [], [], []
    for chunk, action in _replay(policy, two_demo_policy["episodes"]):
        assert chunk.shape == (cfg.n_action_steps, 4)
        pos_err.append(np.linalg.norm(chunk[0, :3] - action[:3]))
        grip_ok.append((chunk[0, 3] > 0.5) == (action[3] > 0.5))
        if abs(action[1]) > 0.05:
            side_ok.append(np.sign(chunk[0, 1]) == np.sign(action[1]))
    assert np.median(pos_err) < 0.03, np.median(pos_err)
    assert np.mean(grip_ok) > 0.85
    assert np.mean(side_ok) > 0.95


class RandomPolicy:
    """Uniform random actions in the safety workspace, with a random gripper: the floor a
    trained policy must clear (behind the Policy interface run_rollout uses)."""

    def __init__(self, like: Policy) -> None:
        self.config, self.fps, self.action_layout = like.config, like.fps, like.action_layout
        self.kind, self.n = "random", like.n_action_steps

    def reset(self, seed: int | None = None) -> None:
        self.rng = np.random.default_rng(seed)

    def observe(self, obs: PolicyObservation) -> None:
        pass

    def act(self, obs: PolicyObservation) -> np.ndarray:
        lo, hi = [0.35, -0.25, 0.02, 0.0], [0.65, 0.25, 0.30, 1.0]
        return self.rng.uniform(lo, hi, size=(self.n, 4))


@pytest.mark.slow
def test_the_trained_policy_lifts_the_block_on_fresh_placements_and_random_does_not(
        two_demo_policy) -> None:
    """The evaluation path scores a real policy: the two-demo policy, run closed loop by
    run_rollout (what `robograsp eval` runs) on 6 scenes it never saw (its two layouts with
    the evaluation stream's jitter), lifts the big block in at least 4; a random policy on
    the same scenes lifts it in none."""
    from robograsp.control.ik import IKController
    from robograsp.evaluation.rollout import run_rollout
    from robograsp.sim.robot_spec import load_robot_spec
    from robograsp.sim.twin import Twin
    from robograsp.tasks.registry import get_task
    from robograsp.tasks.seeding import draw_scene

    trained = Policy.load(two_demo_policy["checkpoint"])
    robot, task = load_robot_spec("rg6"), get_task("pick_big")
    ik = IKController(robot)
    scores = {}
    for name, policy in (("trained", trained), ("random", RandomPolicy(trained))):
        wins = 0
        for i in (0, 1, 8, 9, 16, 17):  # layouts 0 and 1, the demos' (eval stream: new jitter)
            scene = draw_scene(task, "eval", 1000, i, "big_block")
            assert scene.placement.index in (0, 1)
            with Twin(robot, task, scene.target, scene.placement) as twin:
                out = run_rollout(policy, twin, ik, fps=trained.fps,  # type: ignore[arg-type]
                                  max_seconds=8.0, seed=i)
            wins += int(out.success)
        scores[name] = wins
    assert scores["trained"] >= 4 and scores["random"] == 0, scores


def test_overfitting_two_turned_mugs_reproduces_the_wrist_yaw(turned_mug_episodes: Path,
                                                               tmp_path: Path) -> None:
    """The yaw action `[x, y, z, yaw, gripper]`: trained on two demos of the same mug at the
    same spot turned opposite ways, the policy turns the wrist the way each demo did. Its
    state carries no yaw, so it can read the way only from the images."""
    # 400 steps (measured: 98.9 % on the right side, median yaw error 0.079 rad; 600 steps
    # gave 98.9 % and 0.054 in 27 s more, 300 steps 93 % and 0.13).
    cfg, tcfg = _quick(steps=400, batch_size=32, lr=3e-3, log_every=50,
                       checkpoint_every=400)
    cfg = replace(cfg, box_dropout=0.0)
    result = train_policy([turned_mug_episodes], cfg, tcfg, tmp_path / "run", progress=False)
    policy = Policy.load(result.checkpoint)
    assert policy.action_layout == ["x", "y", "z", "yaw", "gripper"]
    yaw_err, side_ok = [], []
    for chunk, action in _replay(policy, turned_mug_episodes):
        assert chunk.shape == (cfg.n_action_steps, 5)
        yaw_err.append(abs(chunk[0, 3] - action[3]))
        if abs(action[3]) > 0.3:
            side_ok.append(np.sign(chunk[0, 3]) == np.sign(action[3]))
    assert len(side_ok) > 40
    assert np.mean(side_ok) > 0.95, np.mean(side_ok)
    assert np.median(yaw_err) < 0.15, np.median(yaw_err)


def test_policy_act_is_repeatable_after_reset(pick_big_episodes: Path, tmp_path: Path) -> None:
    cfg, tcfg = _quick(steps=2)
    run = train_policy([pick_big_episodes], cfg, tcfg, tmp_path / "run", progress=False)
    policy = Policy.load(run.run_dir, expect_policy="robograsp")
    with EpisodeReader(find_episodes([pick_big_episodes])[0]) as ep:
        obs = PolicyObservation({c: ep.image(c, 0) for c in ep.camera_names},
                                ep.array(schema.EE_POSE)[0], 0.0, None)
    first = policy.act(obs)
    policy.reset()
    assert np.array_equal(first, policy.act(obs))
    with pytest.raises(ConfigError, match="wrist"):
        policy.act(replace(obs, images={"front": obs.images["front"]}))

    def act(o: PolicyObservation) -> np.ndarray:
        policy.reset()
        return policy.act(o)

    box = np.array([0, 0.5, 0.5, 0.1, 0.1, 0.9])
    no_box = act(obs)
    # A box of a class the policy never saw (here from another detector's names) is no box.
    assert np.array_equal(act(replace(obs, grasp_box=box, class_names=("teapot",))), no_box)
    assert np.array_equal(act(replace(obs, grasp_box=box, class_names=())), no_box)
    known = replace(obs, grasp_box=box, class_names=(policy.class_names[0],))
    assert not np.array_equal(act(known), no_box)
    fewer = Policy.load(run.run_dir, num_inference_steps=2)
    assert fewer.config.num_inference_steps == 2 and fewer.act(obs).shape == first.shape


@pytest.mark.parametrize("conditioning", ["sum", "token"])
def test_planning_from_frames_encoded_one_by_one_matches_the_whole_history(
        pick_big_episodes: Path, tmp_path: Path, conditioning: str) -> None:
    """A running policy encodes each frame once (when planned, or as it is observed); its
    plans must be those of encoding the whole history at every plan, step after step of a
    real episode, with a box that changes."""
    cfg, tcfg = _quick(steps=2)
    cfg = replace(cfg, box_conditioning=conditioning)
    run = train_policy([pick_big_episodes], cfg, tcfg, tmp_path / "run", progress=False)
    lazy = Policy.load(run.run_dir, action_steps=1)
    eager = Policy.load(run.run_dir, action_steps=1, encode_on_observe=True)
    whole = Policy.load(run.run_dir, action_steps=1)
    whole._per_step = False  # the model gets the stacked history, as registered models do
    with EpisodeReader(find_episodes([pick_big_episodes])[0]) as ep:
        poses = ep.array(schema.EE_POSE)
        steps = [PolicyObservation({c: ep.image(c, t) for c in ep.camera_names}, poses[t],
                                   0.1 * t, np.array([0, 0.4 + 0.02 * t, 0.5, 0.1, 0.1, 0.9]))
                 for t in range(6)]
    for t, obs in enumerate(steps):
        plans = [p.act(obs) for p in (lazy, eager, whole)]
        assert np.allclose(plans[0], plans[1], atol=1e-6), t
        assert np.allclose(plans[0], plans[2], atol=1e-4), t
    assert all("tokens" in h for h in eager._history)


def test_bf16_channels_last_learns_as_fp32_does(pick_big_episodes: Path,
                                                 tmp_path: Path) -> None:
    """The `cpu` reproduction trains with bf16 autocast and NHWC convolutions (where the CPU
    has native bf16): the loss must fall as it does in fp32 on the same data and seed, the
    checkpoint must stay float32 and load into the fp32 Policy, and the run must be
    repeatable."""
    cfg, tcfg = _quick(steps=60, log_every=20, checkpoint_every=60)
    fp32 = train_policy([pick_big_episodes], cfg, tcfg, tmp_path / "fp32", progress=False)
    fast_cfg = replace(tcfg, precision="bf16", channels_last=True)
    fast = train_policy([pick_big_episodes], cfg, fast_cfg, tmp_path / "bf16", progress=False)
    l32 = [m["loss"] for m in read_metrics(fp32.run_dir)]
    l16 = [m["loss"] for m in read_metrics(fast.run_dir)]
    assert l16[-1] < 0.7 * l16[0], l16
    assert abs(l16[-1] - l32[-1]) < 0.1 * l32[-1], (l16, l32)  # measured: 0.3083 vs 0.3082
    # Repeatable: two short bf16 runs log the same losses, step for step (a third 60-step
    # run only made the test a third longer).
    short = replace(fast_cfg, steps=10, log_every=1, checkpoint_every=10)
    once, twice = (train_policy([pick_big_episodes], cfg, short, tmp_path / name,
                                progress=False) for name in ("bf16a", "bf16b"))
    assert [m["loss"] for m in read_metrics(once.run_dir)] == \
        [m["loss"] for m in read_metrics(twice.run_dir)]
    state = checkpoint.load(fast.checkpoint)
    assert all(v.dtype == torch.float32 for v in state["ema"]["model"].values()
               if v.is_floating_point())
    assert state["train_config"]["precision"] == "bf16"
    policy = Policy.load(fast.checkpoint)
    with EpisodeReader(sorted(pick_big_episodes.glob("*.hdf5"))[0]) as ep:
        chunk = policy.act(PolicyObservation({c: ep.image(c, 0) for c in ep.camera_names},
                                             ep.array(schema.EE_POSE)[0],
                                             float(ep.array(schema.GRIPPER)[0, 0]),
                                             ep.array(schema.GRASP_BOX)[0]))
    assert chunk.shape == (cfg.n_action_steps, 4) and np.isfinite(chunk).all()
    with pytest.raises(ConfigError, match="precision"):
        replace(tcfg, precision="fp8")
    # `auto` (the cpu reproduction's): bf16 only where the CPU has it natively; the run
    # records what it resolved to, so a resume on another machine keeps it.
    auto = train_policy([pick_big_episodes], cfg, replace(tcfg, steps=1, precision="auto"),
                        tmp_path / "auto", progress=False)
    resolved = checkpoint.load(auto.checkpoint)["train_config"]["precision"]
    assert resolved == ("bf16" if native_bf16(torch.device("cpu")) else "fp32")


def test_bad_inputs_give_clear_errors(pick_big_episodes: Path, tmp_path: Path) -> None:
    cfg, tcfg = _quick(steps=2)
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(DatasetError, match="no .hdf5 episodes"):
        train_policy([empty], cfg, tcfg, tmp_path / "r0", progress=False)
    with pytest.raises(DatasetError, match="no such file or folder"):
        train_policy([tmp_path / "missing"], cfg, tcfg, tmp_path / "r0", progress=False)

    mixed = tmp_path / "mixed"
    mixed.mkdir()
    files = sorted(pick_big_episodes.glob("*.hdf5"))[:2]
    for f in files:
        (mixed / f.name).write_bytes(f.read_bytes())
    odd = mixed / files[1].name
    with h5py.File(odd, "r+") as h:
        h.attrs["action_layout"] = json.dumps(["x", "y", "z", "grip"])
    with pytest.raises(EpisodeError, match="action_layout") as info:
        train_policy([mixed], cfg, tcfg, tmp_path / "r1", progress=False)
    assert info.value.path == odd

    run = train_policy([pick_big_episodes], cfg, tcfg, tmp_path / "dp", progress=False)
    with pytest.raises(checkpoint.CheckpointError, match="already holds a trained run"):
        train_policy([pick_big_episodes], cfg, tcfg, tmp_path / "dp", progress=False)
    dp_cfg, _ = _quick("dp")
    with pytest.raises(checkpoint.CheckpointError, match="'robograsp' policy"):
        train_policy([pick_big_episodes], dp_cfg, tcfg, tmp_path / "dp", resume=True,
                     progress=False)
    with pytest.raises(checkpoint.CheckpointError, match="'dp' was asked"):
        Policy.load(run.checkpoint, expect_policy="dp")
    with pytest.raises(checkpoint.CheckpointError, match="no such file"):
        Policy.load(tmp_path / "nothing.pt")
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"not a checkpoint")
    with pytest.raises(checkpoint.CheckpointError, match="unreadable"):
        Policy.load(junk)


def _cli_env() -> dict[str, str]:
    return {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(REPO)}


def test_cli_trains_and_prints_json(pick_big_episodes: Path, tmp_path: Path) -> None:
    out = tmp_path / "run"
    proc = subprocess.run(
        [sys.executable, "-m", "robograsp.cli", "train", "--policy", "dp", "--data",
         str(pick_big_episodes), "--preset", "quick", "--steps", "3", "--out", str(out),
         "--threads", "1", "--json"], capture_output=True, text=True, env=_cli_env(),
        timeout=300)
    assert proc.returncode == 0, proc.stderr
    result = json.loads(proc.stdout.strip().splitlines()[-1])
    assert result["steps"] == 3 and result["policy"] == "dp"
    assert Path(result["checkpoint"]).is_file()
    bad = subprocess.run(
        [sys.executable, "-m", "robograsp.cli", "train", "--policy", "dp", "--data",
         str(tmp_path / "nowhere"), "--preset", "quick"], capture_output=True, text=True,
        env=_cli_env(), timeout=120)
    assert bad.returncode == 2 and "nowhere: no such file or folder" in bad.stderr


@pytest.mark.slow
def test_torchrun_trains_on_two_processes(pick_big_episodes: Path, tmp_path: Path) -> None:
    """DDP through torchrun (gloo on CPU): both ranks step together; rank 0 saves."""
    out = tmp_path / "ddp"
    proc = subprocess.run(
        [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node",
         "2", "-m", "robograsp.cli", "train", "--policy", "robograsp", "--data",
         str(pick_big_episodes), "--preset", "quick", "--steps", "4", "--out", str(out),
         "--threads", "1", "--device", "cpu", "--json"], capture_output=True, text=True,
        env=_cli_env(), timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("{")]
    assert len(lines) == 1  # only rank 0 reports
    assert json.loads(lines[0])["world_size"] == 2
    assert json.loads((out / "config.json").read_text())["world_size"] == 2
    assert Policy.load(out).step == 4


def test_box_guidance_runs_from_no_box_through_the_box_to_beyond_it(
        two_demo_policy, tmp_path: Path) -> None:
    """Classifier-free guidance on the box: weight 0 plans as the same policy fed "no box",
    weight 1 is the plain plan, weight 3 moves the plan further from the no-box one than
    the plain plan is (in the box's direction); DP has no box to guide on, and a negative
    weight is refused."""
    ckpt = two_demo_policy["checkpoint"]
    with EpisodeReader(sorted(two_demo_policy["episodes"].glob("*.hdf5"))[0]) as ep:
        obs = PolicyObservation({c: ep.image(c, 0) for c in ep.camera_names},
                                ep.array(schema.EE_POSE)[0], 0.0, ep.array(schema.GRASP_BOX)[0])

    def horizon(weight: float, box: np.ndarray | None) -> np.ndarray:
        policy = Policy.load(ckpt, box_guidance=weight)
        policy.reset(seed=5)
        policy.observe(replace(obs, grasp_box=box))
        return policy.predict_horizon()

    box = obs.grasp_box
    plain, none = horizon(1.0, box), horizon(1.0, None)
    assert np.abs(plain - none).max() > 1e-3, "the box changes nothing: nothing to guide"
    np.testing.assert_allclose(horizon(0.0, box), none, atol=1e-4)
    strong = horizon(3.0, box)
    assert np.linalg.norm(strong - none) > 1.5 * np.linalg.norm(plain - none), (
        np.linalg.norm(strong - none), np.linalg.norm(plain - none))

    cfg, tcfg = _quick("dp", steps=1)
    dp = train_policy([two_demo_policy["episodes"]], cfg, tcfg, tmp_path / "dp", progress=False)
    with pytest.raises(ConfigError, match="takes no grasp box to guide on"):
        Policy.load(dp.checkpoint, box_guidance=2.0)
    with pytest.raises(ConfigError, match="box guidance must be a number >= 0"):
        Policy.load(ckpt, box_guidance=-1.0)
