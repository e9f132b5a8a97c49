"""robograsp/policies/ddim.py against diffusers' DDIMScheduler with the settings the
policies used to build it with (cosine betas, epsilon prediction, samples clipped to
[-1, 1], alpha set to one at the end, leading spacing): the noise levels, the timesteps,
training's noising and a whole sampling loop must agree, or every trained checkpoint
would sample differently from what it learnt."""

from __future__ import annotations

import math

import pytest
import torch

from robograsp.policies.ddim import DDIM, cosine_with_warmup

diffusers = pytest.importorskip("diffusers", reason="the reference implementation")


def _reference(n: int, steps: int) -> "diffusers.DDIMScheduler":
    s = diffusers.DDIMScheduler(num_train_timesteps=n, beta_schedule="squaredcos_cap_v2",
                                clip_sample=True, set_alpha_to_one=True, steps_offset=0,
                                prediction_type="epsilon")
    s.set_timesteps(steps)
    return s


@pytest.mark.parametrize(("n", "steps"), [(100, 8), (100, 10), (100, 16), (100, 3), (50, 7)])
def test_schedule_timesteps_and_sampling_match_the_reference(n: int, steps: int) -> None:
    ours, ref = DDIM(n, steps), _reference(n, steps)
    assert torch.equal(ours.alphas_cumprod, ref.alphas_cumprod)
    assert ours.timesteps().tolist() == ref.timesteps.tolist()
    g = torch.Generator().manual_seed(n + steps)
    clean, noise = torch.rand(6, 10, 5, generator=g) * 2 - 1, torch.randn(6, 10, 5, generator=g)
    t = torch.randint(0, n, (6,), generator=g)
    assert torch.equal(ours.add_noise(clean, noise, t), ref.add_noise(clean, noise, t))
    # A sampling loop with a made-up noise prediction that depends on x and t, large
    # enough that the clipping to [-1, 1] acts.
    x0 = torch.randn(6, 10, 5, generator=g)
    x_ours, x_ref = x0.clone(), x0.clone()
    for t_ours, t_ref in zip(ours.timesteps(), ref.timesteps):
        eps_o = torch.sin(3 * x_ours + t_ours / n) * 1.5
        eps_r = torch.sin(3 * x_ref + t_ref / n) * 1.5
        x_ours = ours.step(eps_o, t_ours, x_ours)
        x_ref = ref.step(eps_r, t_ref, x_ref).prev_sample
    assert torch.equal(x_ours, x_ref), (x_ours - x_ref).abs().max()
    assert x_ours.abs().max() <= 1.0 + 1e-6  # the last step lands on a clipped clean sample


def test_bf16_samples_stay_bf16_as_they_did() -> None:
    ours, ref = DDIM(100, 8), _reference(100, 8)
    x = torch.randn(2, 4, 3).bfloat16()
    eps = torch.randn(2, 4, 3).bfloat16()
    t = ours.timesteps()[0]
    assert ours.step(eps, t, x).dtype == torch.bfloat16
    assert torch.equal(ours.step(eps, t, x), ref.step(eps, t, x).prev_sample)


def test_cosine_warmup_matches_the_reference_rates() -> None:
    from diffusers.optimization import get_cosine_schedule_with_warmup

    rates = []
    for make in (lambda o: cosine_with_warmup(o, 10, 60),
                 lambda o: get_cosine_schedule_with_warmup(o, 10, 60)):
        opt = torch.optim.SGD([torch.nn.Parameter(torch.zeros(1))], lr=2e-3)
        sched = make(opt)
        seen = []
        for _ in range(65):
            seen.append(opt.param_groups[0]["lr"])
            opt.step()
            sched.step()
        rates.append(seen)
    assert rates[0] == rates[1]
    assert rates[0][0] == 0.0 and rates[0][10] == pytest.approx(2e-3) and rates[0][60] == 0.0


def test_bad_step_counts_are_refused() -> None:
    for steps in (0, 101):
        with pytest.raises(ValueError, match="DDIM steps"):
            DDIM(100, steps)
    assert not math.isnan(float(DDIM(100, 100).step(torch.zeros(1), 0, torch.zeros(1))))
