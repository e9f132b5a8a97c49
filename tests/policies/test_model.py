"""The policy network: the DP / RoboGrasp difference, masking, shapes, normalisation."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch

from robograsp.errors import ConfigError
from robograsp.policies.config import PolicyConfig, preset
from robograsp.policies.features import box_feature_dim, box_features
from robograsp.policies.model import DiffusionPolicyModel
from robograsp.policies.normalizer import MinMaxNormalizer

BOX_DIM = box_feature_dim(2)


def _model(policy: str, **overrides: object) -> DiffusionPolicyModel:
    torch.manual_seed(0)
    cfg = replace(preset("quick", policy).policy, p_drop_attn=0.0, **overrides)
    return DiffusionPolicyModel(cfg, BOX_DIM, action_dim=4).eval()


def _batch(cfg: PolicyConfig, b: int = 3, seed: int = 0) -> dict:
    g = torch.Generator().manual_seed(seed)
    h, w = cfg.crop_size
    to = cfg.n_obs_steps
    return {"images": {c: torch.rand(b, to, 3, h, w, generator=g) for c in cfg.cameras},
            "low_dim": torch.rand(b, to, 4, generator=g) * 2 - 1,
            "box": torch.rand(b, to, BOX_DIM, generator=g),
            "action": torch.rand(b, cfg.horizon, 4, generator=g) * 2 - 1}


CONDITIONING = ("sum", "token")


@pytest.mark.parametrize("conditioning", CONDITIONING)
def test_dp_and_robograsp_differ_only_by_the_grasp_box_projection(conditioning: str) -> None:
    dp = dict(_model("dp").named_parameters())
    rg = dict(_model("robograsp", box_conditioning=conditioning).named_parameters())
    assert set(dp) < set(rg)
    extra = set(rg) - set(dp)
    assert extra and all(name.startswith("obs_encoder.box_encoder.") for name in extra)
    assert all(dp[name].shape == rg[name].shape for name in dp)


@pytest.mark.parametrize("conditioning", CONDITIONING)
def test_only_robograsp_reads_the_box(conditioning: str) -> None:
    for policy, reads in (("dp", False), ("robograsp", True)):
        model = _model(policy, box_conditioning=conditioning)
        batch = _batch(model.cfg)
        other = {**batch, "box": torch.zeros_like(batch["box"])}
        a = model.sample(batch, torch.Generator().manual_seed(1))
        b = model.sample(other, torch.Generator().manual_seed(1))
        assert a.shape == (3, model.cfg.horizon, 4)
        assert (not torch.allclose(a, b)) == reads, policy


def test_actions_never_see_the_future() -> None:
    """Action i (at time i - To + 1) sees neither later action tokens nor observations
    after its own time, through self-attention, cross-attention or the obs encoder."""
    model = _model("robograsp")
    net, cfg = model.noise_net, model.cfg
    batch = _batch(cfg)
    tokens = model.encode(batch)
    x = torch.randn(3, cfg.horizon, 4)
    t = torch.full((3,), 10)
    base = net(x, t, tokens)
    x2 = x.clone()
    x2[:, 5:] += 1.0
    changed = net(x2, t, tokens)
    assert torch.allclose(base[:, :5], changed[:, :5], atol=1e-6)
    assert not torch.allclose(base[:, 5:], changed[:, 5:])
    tokens2 = tokens.clone()
    tokens2[:, 1] += 1.0  # the newest observation (time To - 1 = 1)
    seen = net(x, t, tokens2)
    assert torch.allclose(base[:, :1], seen[:, :1], atol=1e-6)
    assert not torch.allclose(base[:, 1:], seen[:, 1:])


def test_a_box_token_is_seen_from_its_own_step_on() -> None:
    """With the box as its own token, the newest step's box changes the actions from that
    step on and none before it; an older box reaches every action."""
    model = _model("robograsp", box_conditioning="token")
    net, cfg = model.noise_net, model.cfg
    batch = _batch(cfg)
    tokens = model.encode(batch)
    assert tokens.shape[1] == 2 * cfg.n_obs_steps
    x, t = torch.randn(3, cfg.horizon, 4), torch.full((3,), 10)
    base = net(x, t, tokens)
    newest = batch["box"].clone()
    newest[:, -1] = torch.rand_like(newest[:, -1]) + 1.0
    seen = net(x, t, model.encode({**batch, "box": newest}))
    assert torch.allclose(base[:, :1], seen[:, :1], atol=1e-6)
    assert not torch.allclose(base[:, 1:], seen[:, 1:])
    oldest = batch["box"].clone()
    oldest[:, 0] = torch.rand_like(oldest[:, 0]) + 1.0
    moved = net(x, t, model.encode({**batch, "box": oldest}))
    assert (moved - base).abs().amax(dim=(0, 2)).min() > 1e-6


@pytest.mark.parametrize("conditioning", CONDITIONING)
@pytest.mark.parametrize("cond_layers", [0, 1])
def test_the_inference_decoder_computes_what_the_training_one_does(
        conditioning: str, cond_layers: int) -> None:
    """act() decodes through a lean path over the same weights (no nn.TransformerDecoder);
    it must give the same noise prediction, masks included, for both conditionings and for
    the MLP and the transformer condition encoder."""
    model = _model("robograsp", box_conditioning=conditioning, n_cond_layers=cond_layers)
    net, cfg = model.noise_net, model.cfg
    tokens = model.encode(_batch(cfg)).detach()
    x, t = torch.randn(3, cfg.horizon, 4), torch.full((3,), 10)
    calls: list[int] = []
    stack = net.decoder.forward
    net.decoder.forward = lambda *a, **k: calls.append(1) or stack(*a, **k)
    with torch.no_grad():
        fast = net(x, t, tokens)
    assert not calls  # the lean path ran
    slow = net(x, t, tokens).detach()  # with gradients: the training path
    assert calls == [1]
    assert torch.allclose(fast, slow, atol=1e-5), (fast - slow).abs().max()
    x2 = x.clone()
    x2[:, 5:] += 1.0  # later actions still do not reach earlier ones
    with torch.no_grad():
        assert torch.allclose(net(x2, t, tokens)[:, :5], fast[:, :5], atol=1e-6)


def test_training_loss_is_a_finite_scalar_with_gradients() -> None:
    model = _model("robograsp").train()
    loss = model(_batch(model.cfg), torch.Generator().manual_seed(0))
    assert loss.ndim == 0 and torch.isfinite(loss)
    loss.backward()
    grads = [p.grad for p in model.obs_encoder.box_encoder.parameters()]
    assert all(g is not None and g.abs().sum() > 0 for g in grads)


def test_normalizer_round_trip_and_range() -> None:
    rng = np.random.default_rng(0)
    data = rng.uniform([-0.2, 0.0, 0.3], [0.5, 0.0, 0.9], size=(200, 3))  # dim 1 constant
    norm = MinMaxNormalizer.fit(data)
    y = norm.normalize(data)
    assert y[:, [0, 2]].min() == pytest.approx(-1.0) and y[:, [0, 2]].max() == pytest.approx(1.0)
    assert np.allclose(y[:, 1], 0.0)
    assert np.allclose(norm.unnormalize(y), data)
    again = MinMaxNormalizer.from_state_dict(norm.state_dict())
    t = torch.from_numpy(data)
    assert torch.allclose(again.unnormalize(again.normalize(t)), t)
    with pytest.raises(ConfigError, match="NaN"):
        MinMaxNormalizer.fit(np.array([[np.nan, 1.0]]))


def test_box_features_encode_no_box_as_zeros_and_map_classes() -> None:
    boxes = np.array([[1, 0.5, 0.4, 0.1, 0.2, 0.9],   # episode class 1
                      [0, 0.0, 0.0, 0.0, 0.0, 0.0]])  # no box
    feats = box_features(boxes, class_index=[2, 0], n_classes=3)  # episode 1 -> vocab 0
    assert feats.shape == (2, box_feature_dim(3))
    assert feats[0].tolist() == pytest.approx([1, 0, 0, 0.5, 0.4, 0.1, 0.2, 1])
    assert not feats[1].any()


def test_config_rejects_bad_values_by_name() -> None:
    with pytest.raises(ConfigError, match="policy"):
        PolicyConfig(policy="act")
    with pytest.raises(ConfigError, match="crop_size"):
        PolicyConfig(image_size=(64, 64), crop_size=(72, 72))
    with pytest.raises(ConfigError, match="n_action_steps"):
        PolicyConfig(horizon=8, n_action_steps=9)
    with pytest.raises(ConfigError, match="preset"):
        preset("huge", "dp")
    with pytest.raises(ConfigError, match="box_conditioning"):
        PolicyConfig(box_conditioning="concat")


@pytest.mark.parametrize("conditioning", CONDITIONING)
def test_dp_and_robograsp_start_from_the_same_weights_but_the_box_projection(
        conditioning: str) -> None:
    """Under one seed every shared parameter is equal at initialisation, so the ablation
    differs by the box alone (the box projection draws from a fork of the RNG)."""
    dp = dict(_model("dp").named_parameters())
    rg = dict(_model("robograsp", box_conditioning=conditioning).named_parameters())
    for name, value in dp.items():
        assert torch.equal(value, rg[name]), f"{name} differs at initialisation"


@pytest.mark.parametrize("conditioning", CONDITIONING)
def test_the_box_alone_can_choose_the_action(conditioning: str) -> None:
    """Two targets in one scene: the same images and state, a different box, opposite
    actions (PickGoods-shuffled in miniature). A diffusion policy that cannot tell the two
    apart samples one of the two modes for both (seen: -0.62 and -0.63 with the boxes made
    equal); one that reads its box puts each sample on its own side."""
    torch.manual_seed(0)
    model = _model("robograsp", box_conditioning=conditioning).train()
    cfg = model.cfg
    batch = _batch(cfg, b=2)
    batch["images"] = {c: v[:1].expand_as(v).clone() for c, v in batch["images"].items()}
    batch["low_dim"] = batch["low_dim"][:1].expand_as(batch["low_dim"]).clone()
    boxes = torch.zeros_like(batch["box"])
    boxes[0, :, 0], boxes[1, :, 1] = 1.0, 1.0  # class one-hot
    boxes[0, :, 2:4], boxes[1, :, 2:4] = 0.25, 0.75  # where the box is
    boxes[:, :, 4:6], boxes[:, :, 6] = 0.1, 1.0  # size, present
    batch["box"] = boxes
    batch["action"] = torch.tensor([0.6, -0.6])[:, None, None].expand(2, cfg.horizon, 4).clone()
    big = {k: ({c: v.repeat(8, 1, 1, 1, 1) for c, v in val.items()} if k == "images"
               else val.repeat(8, *[1] * (val.ndim - 1))) for k, val in batch.items()}
    # The learning rate decays to zero: at a constant 3e-3 the model still swings between
    # modes, and where it stops depends on the CPU's kernels (200 steps on one AMD EPYC
    # ended on -0.28 / -0.55, both on one side, where another machine had 0.30 / -0.57).
    steps = 300
    opt = torch.optim.AdamW(model.parameters(), lr=3e-3)
    schedule = torch.optim.lr_scheduler.CosineAnnealingLR(opt, steps)
    g = torch.Generator().manual_seed(0)
    for _ in range(steps):
        opt.zero_grad()
        model(big, g).backward()
        opt.step()
        schedule.step()
    out = model.eval().sample(batch, torch.Generator().manual_seed(1)).mean(dim=(1, 2))
    # Each on its own side, well apart (seen: 0.47 / -0.57 with tokens, 0.43 / -0.58
    # summed, on one thread; a model blind to the box: -0.62 / -0.63).
    assert out[0] > 0.0 > out[1] and out[0] - out[1] > 0.5, out
