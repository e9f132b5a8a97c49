"""A policy that reads the grasp box's angle (`PolicyConfig.box_angle`): the orientation
features, the model choosing the wrist yaw from the box's turn alone, and training and run
time giving the policy the same features from the same oriented boxes."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import h5py
import numpy as np
import pytest
import torch

from robograsp.collect import CollectConfig, collect
from robograsp.data import schema
from robograsp.data.reader import EpisodeReader
from robograsp.errors import ConfigError, EpisodeError
from robograsp.policies.config import PolicyConfig, preset
from robograsp.policies.dataset import PolicyDataset
from robograsp.policies.features import box_feature_dim, box_features, box_orientation
from robograsp.policies.model import DiffusionPolicyModel
from robograsp.policies.policy import Policy, PolicyObservation
from robograsp.policies.train import train_policy


def _obb(w: float, h: float, degrees: float, conf: float = 0.9) -> list[float]:
    return [0.0, 0.5, 0.5, w, h, math.radians(degrees), conf]


def test_orientation_is_smooth_across_a_half_turn_and_zero_without_a_direction() -> None:
    # Turned by ~pi is the same box: 1 degree and 179 degrees are neighbours.
    a, b = box_orientation(np.array([_obb(0.3, 0.1, 1.0), _obb(0.3, 0.1, 179.0)]))
    assert np.abs(a - b).max() < 0.04  # 2 degrees apart: 0.5 * sin(2 * 2 deg) = 0.035
    # A quarter turn is the opposite reading; the elongation sets the length.
    flat, upright = box_orientation(np.array([_obb(0.3, 0.1, 0.0), _obb(0.3, 0.1, 90.0)]))
    assert flat == pytest.approx([0.5, 0.0]) and upright == pytest.approx([-0.5, 0.0], abs=1e-6)
    # A square has no direction, whatever angle the fit gave; no box is no orientation.
    square, none = box_orientation(np.array([_obb(0.2, 0.2, 37.0), _obb(0.3, 0.1, 45.0, 0.0)]))
    assert not square.any() and not none.any()


def test_the_angle_features_follow_the_box_features_and_need_matching_boxes() -> None:
    boxes = np.array([[1, 0.5, 0.4, 0.1, 0.2, 0.9], [0, 0, 0, 0, 0, 0]])
    obbs = np.array([_obb(0.3, 0.1, 45.0), _obb(0.3, 0.1, 45.0)])
    feats = box_features(boxes, class_index=[2, 0], n_classes=3, obbs=obbs)
    assert feats.shape == (2, box_feature_dim(3, angle=True)) == (2, 10)
    assert feats[0].tolist() == pytest.approx([1, 0, 0, 0.5, 0.4, 0.1, 0.2, 1, 0.0, 0.5],
                                              abs=1e-6)
    assert not feats[1].any()  # no axis-aligned box: nothing, whatever the oriented one says
    with pytest.raises(ValueError, match="do not match"):
        box_features(boxes, [2, 0], 3, obbs=obbs[:1])
    with pytest.raises(ConfigError, match="box_angle: policy 'dp' takes no grasp box"):
        PolicyConfig(policy="dp", box_angle=True)


def test_turning_the_box_alone_turns_the_wrist() -> None:
    """Two turned mugs in one scene, seen the same: the same images, state and box
    position and size, only the oriented box turned by 90 degrees, and opposite wrist-yaw
    actions (PickCup-yaw in miniature). The box goes through box_features as at run time."""
    torch.manual_seed(0)
    cfg = replace(preset("quick", "robograsp").policy, p_drop_attn=0.0, box_angle=True)
    dim = box_feature_dim(2, angle=True)
    model = DiffusionPolicyModel(cfg, dim, action_dim=5).train()
    g = torch.Generator().manual_seed(0)
    h, w = cfg.crop_size
    to = cfg.n_obs_steps
    image = {c: torch.rand(1, to, 3, h, w, generator=g).expand(2, -1, -1, -1, -1).clone()
             for c in cfg.cameras}
    low = (torch.rand(1, to, 4, generator=g) * 2 - 1).expand(2, -1, -1).clone()
    aligned = np.array([[0, 0.5, 0.5, 0.3, 0.3, 0.9]] * 2)
    turned = np.array([_obb(0.3, 0.05, 0.0), _obb(0.3, 0.05, 90.0)])  # a handle: long, thin
    box = torch.from_numpy(box_features(aligned, [0, 1], 2, turned))[:, None].expand(2, to, dim)
    action = torch.tensor([0.6, -0.6])[:, None, None].expand(2, cfg.horizon, 5).clone()
    batch = {"images": image, "low_dim": low, "box": box.clone(), "action": action}
    big = {k: ({c: v.repeat(8, 1, 1, 1, 1) for c, v in val.items()} if k == "images"
               else val.repeat(8, *[1] * (val.ndim - 1))) for k, val in batch.items()}
    opt = torch.optim.AdamW(model.parameters(), lr=3e-3)
    for _ in range(500):  # two columns apart, not four as in the box-alone test: slower
        opt.zero_grad()
        model(big, g).backward()
        opt.step()
    out = model.eval().sample(batch, torch.Generator().manual_seed(1)).mean(dim=(1, 2))
    # Each turn on its own side (seen: 0.55 / -0.43). The same model given the boxes
    # without their angle (box_angle off) samples no side per box: -0.66 / -0.36.
    assert out[0] > 0.0 > out[1] and out[0] - out[1] > 0.5, out


@pytest.fixture(scope="module")
def turned_cups(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("turned_cups")
    collect(CollectConfig(task="pick_cup_yaw", target="grey_mug", episodes=2, out=out,
                          seed=3), progress=False)
    return out


@pytest.mark.slow
def test_training_and_run_time_give_the_policy_the_same_angle(turned_cups: Path,
                                                              tmp_path: Path) -> None:
    p = preset("quick", "robograsp")
    cfg = replace(p.policy, box_angle=True, box_source="gt")
    paths = sorted(turned_cups.glob("*.hdf5"))
    data = PolicyDataset(paths, cfg, progress=False)
    n = len(data.class_names)
    assert data.box_dim == box_feature_dim(n, angle=True)
    result = train_policy(paths, cfg, replace(p.train, steps=2, checkpoint_every=2),
                          tmp_path / "run", progress=False)
    policy = Policy.load(result.checkpoint)
    assert policy.config.box_angle
    turns = []
    for ep, path in zip(data.episodes, paths):
        with EpisodeReader(path) as r:
            obbs = r.array(schema.GRASP_OBB)
            np.testing.assert_allclose(ep.boxes[:, n + 5:], box_orientation(obbs), atol=1e-6)
            for t in (0, len(r) // 2):
                obs = PolicyObservation(
                    {c: r.image(c, t) for c in cfg.cameras}, r.array(schema.EE_POSE)[t],
                    float(r.array(schema.GRIPPER)[t, 0]), r.array(schema.GRASP_BOX)[t],
                    tuple(r.meta.class_names), obbs[t])
                seen = policy._features(obs)["box"]  # noqa: SLF001 - what act() encodes
                np.testing.assert_allclose(seen, ep.boxes[t], atol=1e-6)
                blind = policy._features(replace(obs, grasp_obb=None))["box"]  # noqa: SLF001
                assert not blind[n + 5:].any() and blind[:n + 5].tolist() == \
                    ep.boxes[t, :n + 5].tolist()
            turns.append(ep.boxes[0, n + 5:])
    assert np.abs(turns[0] - turns[1]).max() > 0.05, "the two mugs were not turned apart"


@pytest.mark.slow
def test_a_policy_reading_the_angle_names_the_episode_without_oriented_boxes(
        turned_cups: Path, tmp_path: Path) -> None:
    cfg = replace(preset("quick", "robograsp").policy, box_angle=True)
    old = tmp_path / "old.hdf5"
    old.write_bytes(sorted(turned_cups.glob("*.hdf5"))[0].read_bytes())
    with h5py.File(old, "a") as f:
        del f[schema.GRASP_OBB], f[schema.OBJECT_OBBS]
        f.attrs["version"] = 1
    with pytest.raises(EpisodeError, match=r"old\.hdf5.*no observations/grasp_obb"):
        PolicyDataset([old], replace(cfg, box_source="gt"), progress=False)
    # Labels from an axis-aligned detector give no angle to train on.
    with h5py.File(old, "a") as f:
        f.create_dataset(schema.GRASP_BOX_PRED, data=f[schema.GRASP_BOX][()])
    with pytest.raises(EpisodeError, match=r"old\.hdf5.*no observations/grasp_obb_pred"):
        PolicyDataset([old], replace(cfg, box_source="pred"), progress=False)
    PolicyDataset([old], replace(cfg, box_angle=False, box_source="pred"), progress=False)
