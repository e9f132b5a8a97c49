"""Episodes for the policy tests: real expert demonstrations recorded in the twin."""

from __future__ import annotations

from pathlib import Path

import pytest

from robograsp.collect import CollectConfig, collect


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
