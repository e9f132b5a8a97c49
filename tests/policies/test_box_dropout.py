"""Box dropout teaches "no detection" on unprompted tasks and never erases a prompt: the
prompt box is what tells a PickGoods policy which item to pick."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pytest
import torch

from robograsp.collect import CollectConfig, collect
from robograsp.policies.config import preset
from robograsp.policies.dataset import PolicyDataset, find_episodes


@pytest.fixture(scope="module")
def pick_goods_episodes(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("pick_goods")
    collect(CollectConfig(task="pick_goods", episodes=2, out=out, seed=4), progress=False)
    return out


def _dropped_share(data: Path) -> float:
    cfg = replace(preset("quick", "robograsp").policy, box_dropout=0.9)
    dataset = PolicyDataset(find_episodes([data]), cfg, successful_only=False,
                            progress=False)
    g = torch.Generator().manual_seed(0)
    indices = list(range(min(len(dataset), 64)))
    dropped = total = 0
    for _ in range(5):
        box = dataset.batch(indices, g)["box"]
        empty = (box == 0).flatten(1).all(dim=1)
        dropped += int(empty.sum())
        total += len(indices)
    return dropped / total


def test_the_prompt_box_is_never_dropped(pick_goods_episodes: Path) -> None:
    assert _dropped_share(pick_goods_episodes) == 0.0


def test_an_unprompted_task_still_learns_without_a_box(pick_big_episodes: Path) -> None:
    assert 0.8 < _dropped_share(pick_big_episodes) < 0.97  # box_dropout 0.9
