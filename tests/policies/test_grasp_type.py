"""Grasp-type box features (`box_grasp_type`): the box also says how its class is grasped
(handle, wall, diameter), so what a policy learns on one class carries to another class
grasped the same way, the few-shot cups of PickCup among them."""

from __future__ import annotations

import re
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from robograsp.collect import CollectConfig, collect
from robograsp.errors import ConfigError, EpisodeError, TaskError
from robograsp.policies.config import preset
from robograsp.policies.features import box_feature_dim, box_features
from robograsp.policies.model import DiffusionPolicyModel
from robograsp.policies.policy import Policy, PolicyObservation
from robograsp.tasks.objects import GRASP_STRATEGIES
from robograsp.tasks.registry import get_task, grasp_strategy

HANDLE, WALL = GRASP_STRATEGIES.index("handle"), GRASP_STRATEGIES.index("wall")


def test_every_class_of_every_task_has_its_objects_strategy() -> None:
    assert grasp_strategy("grey_mug") == grasp_strategy("green_mug") == "handle"
    assert grasp_strategy("blue_plastic_cup") == "wall"
    assert grasp_strategy("big_block") == "diameter"
    for name in ("pick_big", "pick_cup", "pick_goods", "pick_big_confusers",
                 "pick_goods_shuffled", "pick_cup_yaw"):
        task = get_task(name)
        for obj in task.objects:
            assert grasp_strategy(obj.name) == obj.strategy
    with pytest.raises(TaskError, match="'teapot' has no grasp strategy"):
        grasp_strategy("teapot")


def test_the_grasp_type_one_hot_follows_the_box_class() -> None:
    boxes = np.array([[1, 0.5, 0.4, 0.1, 0.2, 0.9],   # episode class 1 -> vocab 0
                      [0, 0.3, 0.3, 0.1, 0.1, 0.8],   # episode class 0 -> vocab 2
                      [0, 0.0, 0.0, 0.0, 0.0, 0.0]])  # no box
    strategies = [HANDLE, WALL, HANDLE]  # per vocabulary class
    feats = box_features(boxes, class_index=[2, 0], n_classes=3, strategies=strategies)
    assert feats.shape == (3, box_feature_dim(3, grasp_type=True)) == (3, 3 + 5 + 3)
    assert feats[0].tolist() == pytest.approx([1, 0, 0, 0.5, 0.4, 0.1, 0.2, 1, 0, 1, 0])
    assert feats[1, -3:].tolist() == [0, 1, 0]  # vocab 2: handle
    assert not feats[2].any()  # no box, no grasp type
    # With the angle too, the grasp type comes after the two orientation features.
    obbs = np.zeros((3, 7))
    obbs[:, 3:5], obbs[:, 6] = (0.2, 0.1), 1.0
    both = box_features(boxes, [2, 0], 3, obbs, strategies)
    assert both.shape[-1] == box_feature_dim(3, angle=True, grasp_type=True) == 13
    assert both[0, 8:10].tolist() == pytest.approx([1 / 3, 0.0])
    assert both[0, -3:].tolist() == [0, 1, 0]
    with pytest.raises(ValueError, match="2 grasp strategies for 3 classes"):
        box_features(boxes, [2, 0], 3, strategies=[HANDLE, WALL])


def test_a_class_with_no_demos_acts_as_the_classes_of_its_grasp_type() -> None:
    """Eight classes, alternately handle and wall; training shows only the first two (a
    handled mug, action +0.6, and a walled cup, -0.6), everything else equal. The six
    classes that never appear sample, through their grasp type, the side of the trained
    class grasped the same way (seen: every one of the six). With the grasp type zeroed
    (the feature broken) an unseen class has only its untrained one-hot to go on, and
    the six fall where they may (seen: 4 of 6 on their type's side)."""
    torch.manual_seed(0)
    n = 8
    strategies = [HANDLE, WALL] * (n // 2)
    dim = box_feature_dim(n, grasp_type=True)
    cfg = replace(preset("quick", "robograsp").policy, p_drop_attn=0.0)
    model = DiffusionPolicyModel(cfg, dim, action_dim=4).train()
    g = torch.Generator().manual_seed(0)
    h, w = cfg.crop_size
    to = cfg.n_obs_steps

    def batch(classes: list[int]) -> dict:
        b = len(classes)
        raw = np.array([[c, 0.5, 0.5, 0.1, 0.1, 1.0] for c in classes])
        box = box_features(raw, range(n), n, strategies=strategies)
        return {"images": {c: torch.full((b, to, 3, h, w), 0.5) for c in cfg.cameras},
                "low_dim": torch.zeros(b, to, 4),
                "box": torch.from_numpy(box)[:, None].expand(b, to, dim).clone()}

    train = batch([0, 1] * 8)
    train["action"] = torch.tensor([0.6, -0.6] * 8)[:, None, None].expand(
        16, cfg.horizon, 4).clone()
    opt = torch.optim.AdamW(model.parameters(), lr=3e-3)
    for _ in range(200):
        opt.zero_grad()
        model(train, g).backward()
        opt.step()
    out = model.eval().sample(batch(list(range(n))), torch.Generator().manual_seed(1))
    side = out.mean(dim=(1, 2)).tolist()
    print("mean action per class:", [round(v, 2) for v in side])
    assert side[0] > 0.0 > side[1], side  # learnt
    wrong = [c for c in range(2, n) if (side[c] > 0) != (strategies[c] == HANDLE)]
    assert not wrong, f"unseen classes {wrong} not on their grasp type's side: {side}"


def test_a_policy_trained_with_grasp_types_keeps_its_class_map(tmp_path: Path) -> None:
    """End to end on PickCup episodes: the checkpoint stores each class's strategy, the
    loaded policy encodes a box with it, and a checkpoint whose map was lost is refused."""
    from robograsp.policies import checkpoint
    from robograsp.policies.train import train_policy

    collect(CollectConfig(task="pick_cup", target="grey_mug", episodes=1, out=tmp_path / "ep",
                          seed=5), progress=False)
    p = preset("quick", "robograsp")
    result = train_policy([tmp_path / "ep"], replace(p.policy, box_grasp_type=True),
                          replace(p.train, steps=2, checkpoint_every=2, num_threads=1),
                          tmp_path / "run", progress=False)
    state = checkpoint.load(result.checkpoint)
    names = state["class_names"]
    assert state["class_strategies"] == [grasp_strategy(n) for n in names]
    assert state["box_dim"] == box_feature_dim(len(names), grasp_type=True)
    policy = Policy.load(result.checkpoint)
    image = np.zeros((96, 128, 3), np.uint8)
    obs = PolicyObservation({"front": image, "wrist": image}, np.array([0.5, 0, 0.3, 1, 0, 0, 0]),
                            0.0, np.array([names.index("green_mug"), 0.5, 0.5, 0.1, 0.1, 0.9]),
                            tuple(names))
    feats = policy._features(obs)["box"]
    assert feats[-3:].tolist() == [0, 1, 0]  # the green mug's handle
    assert policy.act(obs).shape[1] == len(policy.action_layout)

    for lost in (None, 5, ["handle"], ["teapot"] * len(names)):
        state["class_strategies"] = lost
        with pytest.raises(ConfigError, match=re.escape(f"class strategies {lost!r}")):
            Policy(state)


def test_a_class_without_a_strategy_is_refused_naming_an_episode(tmp_path: Path) -> None:
    import json

    import h5py

    from robograsp.policies.dataset import PolicyDataset

    res = collect(CollectConfig(task="pick_big", episodes=1, out=tmp_path, seed=5),
                  progress=False)
    with h5py.File(res.paths[0], "r+") as f:  # a lab's own label set, with a new class
        names = json.loads(f.attrs["class_names"])
        f.attrs["class_names"] = json.dumps([*names[:-1], "teapot"])
    cfg = replace(preset("quick", "robograsp").policy, box_grasp_type=True)
    with pytest.raises(EpisodeError, match=f"{res.paths[0].name}.*'teapot' has no grasp"):
        PolicyDataset([res.paths[0]], cfg)
