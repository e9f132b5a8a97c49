"""Episodes for the policy tests: real expert demonstrations recorded in the twin, and the
two-demo policy trained on two of them once, in the pytest cache."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path
from typing import Any

import pytest

from robograsp.collect import CollectConfig, collect
from tests.cached import cached_build


@pytest.fixture(autouse=True)
def _one_torch_thread() -> Iterator[None]:
    """Each test here trains in-process on one torch thread, then gives the worker its
    setting back. Two xdist workers on two cores, each with torch's default of a thread per
    core, left these small-batch trainings waiting on each other's threads: this folder took
    400 s on 2 workers with 2 threads each and 289 s with 1 (2026-12-23). Only here: other
    folders run torch in the app's own threads (the live detector), at torch's default."""
    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.fixture(scope="session")
def pick_big_episodes(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Four PickBig demonstrations (two placements left of the gripper, two right)."""
    out = tmp_path_factory.mktemp("pick_big")
    collect(CollectConfig(task="pick_big", episodes=4, out=out, seed=3), progress=False)
    return out


@pytest.fixture(scope="session")
def two_episodes(pick_big_episodes: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The first two of them (one left, one right), for the overfitting test."""
    out = tmp_path_factory.mktemp("two")
    for path in sorted(pick_big_episodes.glob("*.hdf5"))[:2]:
        (out / path.name).write_bytes(path.read_bytes())
    return out


@pytest.fixture(scope="session")
def turned_mug_episodes(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Two PickCup-yaw demonstrations of the grey mug at the same spot (within 2 mm),
    turned opposite ways (-68 and +69 deg): only the image says which way to turn the
    wrist."""
    out = tmp_path_factory.mktemp("turned_mug")
    collect(CollectConfig(task="pick_cup_yaw", target="grey_mug", placement=0, episodes=2,
                          out=out, seed=2), progress=False)
    return out


# The policy every evaluation-path test can hold to a score: RoboGrasp (the quick preset)
# trained on two PickBig demonstrations, one placement left and one right of the gripper.
TWO_DEMO_POLICY = {"task": "pick_big", "seed": 3, "episodes": 4, "keep": 2, "policy": "robograsp",
                   "steps": 600, "batch_size": 32, "lr": 3e-3, "box_dropout": 0.0,
                   "num_threads": 1}
_POLICY_CODE = ("robograsp/policies", "robograsp/tasks", "robograsp/sim", "robograsp/experts",
                "robograsp/control", "robograsp/data", "robograsp/collect.py",
                "robograsp/actions.py", "robograsp/geometry.py", "robograsp/episode.py")


@pytest.fixture(scope="session")
def two_demo_policy(request: pytest.FixtureRequest,
                    tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """The two-demo policy, trained once (about a minute on one core) into the pytest cache
    with the episodes it learnt from: `episodes` (their folder), `run_dir`, `checkpoint`,
    `config` (the PolicyConfig it was trained with)."""
    from robograsp.policies.config import preset
    from robograsp.policies.train import train_policy

    c = TWO_DEMO_POLICY
    p = preset("quick", c["policy"])
    cfg = replace(p.policy, box_dropout=c["box_dropout"])

    def build(folder: Path) -> dict[str, Any]:
        every = folder / "all"
        collect(CollectConfig(task=c["task"], episodes=c["episodes"], out=every, seed=c["seed"]),
                progress=False)
        (folder / "episodes").mkdir()
        for path in sorted(every.glob("*.hdf5"))[:c["keep"]]:  # one left, one right
            path.rename(folder / "episodes" / path.name)
        tcfg = replace(p.train, num_threads=c["num_threads"], steps=c["steps"],
                       batch_size=c["batch_size"], lr=c["lr"], log_every=50,
                       checkpoint_every=c["steps"])
        result = train_policy([folder / "episodes"], cfg, tcfg, folder / "run", progress=False)
        return {"checkpoint": str(result.checkpoint.relative_to(folder)),
                "final_loss": result.final_loss, "spec": c}

    folder, record = cached_build(request, tmp_path_factory, "two_demo_policy", c, _POLICY_CODE,
                                  build)
    return {"episodes": folder / "episodes", "run_dir": folder / "run",
            "checkpoint": folder / record["checkpoint"], "config": cfg}
