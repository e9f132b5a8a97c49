"""The run-time Policy API, used by evaluation and the app.

    policy = Policy.load("runs/pick_big_rg")       # a run folder or a .pt file
    policy.reset()                                 # at the start of every rollout
    chunk = policy.act(PolicyObservation(...))     # (n_action_steps, A) in robot units
    policy.observe(PolicyObservation(...))         # each step while the chunk executes

The policy keeps the last `n_obs_steps` observations (repeating the first one at the start of a
rollout, as training pads), runs the EMA weights and returns the executed prefix of the
predicted horizon, already un-normalised: for the twin's layout, tool x, y, z [m] in the
base frame and the gripper command in [0, 1].
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import torch

from robograsp.actions import GRIPPER_MODES, GripperLatch
from robograsp.data.schema import NO_BOX, NO_OBB, OBB_FIELDS
from robograsp.errors import ConfigError, unknown_choice
from robograsp.policies import checkpoint
from robograsp.policies.config import PolicyConfig, check_box_guidance, config_from_dict
from robograsp.policies.features import box_features, center_crop, low_dim, resize_image
from robograsp.policies.normalizer import MinMaxNormalizer
from robograsp.policies.registry import get_policy
from robograsp.tasks.objects import GRASP_STRATEGIES


@dataclass(frozen=True)
class PolicyObservation:
    """One step. images: camera -> (H, W, 3) uint8 RGB; ee_pose (7,) tool pose in the base
    frame; gripper: closure 0..1; grasp_box: (6,) GRASP_BOX_FIELDS with the class id in
    `class_names` (the policy's vocabulary unless given), or None for no box; grasp_obb:
    (7,) OBB_FIELDS, the oriented box `grasp_box` is drawn around, for a policy that reads
    the box's angle (`config.box_angle`; None: orientation 0, as for a prompt)."""

    images: dict[str, np.ndarray]
    ee_pose: np.ndarray
    gripper: float
    grasp_box: np.ndarray | None = None
    class_names: tuple[str, ...] | None = None
    grasp_obb: np.ndarray | None = None


class Policy:
    def __init__(self, state: dict, device: str | torch.device = "cpu",
                 seed: int = 0, num_inference_steps: int | None = None,
                 action_steps: int | None = None, gripper: str = "latch",
                 encode_on_observe: bool = False, box_guidance: float = 1.0) -> None:
        """gripper: "latch" (the gripper command made decisive: robograsp/actions.py
        GripperLatch, the default) or "raw" (the model's command as predicted).

        box_guidance: classifier-free guidance on the grasp box (RoboGrasp only): 1 (the
        default) samples as trained, 0 as if there were no box, above 1 leans harder on the
        box (each plan then runs the noise net on twice the batch, and each step is encoded
        with and without its box). Its unconditional half is what box dropout trained: a
        policy trained with box_dropout 0, or on prompted episodes only (a prompt is never
        dropped), has no unconditional model to guide from.

        Each observation step is encoded once, by itself, and its tokens are kept with the
        history, so planning encodes only the steps it has not seen. encode_on_observe:
        encode every step as it is observed (while the previous chunk executes) rather than
        when a plan needs it; a running robot then waits only for the newest frame and the
        sampler between chunks, at the price of encoding steps no plan may use. The plans
        are the same either way (tests/policies/test_training.py)."""
        where = state.get("path", "checkpoint")
        self.config: PolicyConfig = config_from_dict(PolicyConfig, state["policy_config"], where)
        if num_inference_steps is not None:
            # DDIM can sample with fewer steps than it trained with: latency for quality.
            self.config = replace(self.config, num_inference_steps=num_inference_steps)
        if action_steps is not None:
            # Executing a shorter prefix replans more often (more closed-loop, more compute);
            # the model is unchanged, PolicyConfig validates the range against the horizon.
            self.config = replace(self.config, n_action_steps=action_steps)
        self.class_names: list[str] = list(state["class_names"])
        # The class -> grasp strategy map the policy trained with (box_grasp_type only).
        strategies = state.get("class_strategies")
        if self.config.box_grasp_type and (not isinstance(strategies, (list, tuple))
                                           or len(strategies) != len(self.class_names)
                                           or any(s not in GRASP_STRATEGIES
                                                  for s in strategies)):
            raise ConfigError(f"{where}: box_grasp_type, but the checkpoint's class "
                              f"strategies {strategies!r} do not name one of "
                              f"{list(GRASP_STRATEGIES)} per class {self.class_names}")
        self._strategies = ([GRASP_STRATEGIES.index(s) for s in strategies]
                            if self.config.box_grasp_type else None)
        self.action_layout: list[str] = list(state["action_layout"])
        self.step: int = int(state["step"])
        self.fps: float = float(state["fps"])
        self.tasks: list[str] = list(state["tasks"])
        self.path = where
        self.device = torch.device(device)
        self.model = get_policy(self.config.policy).build(
            self.config, int(state["box_dim"]), int(state["action_dim"]), None)
        self.model.load_state_dict(state["ema"]["model"])
        self.model.to(self.device).eval()
        self.action_normalizer = MinMaxNormalizer.from_state_dict(state["normalizers"]["action"])
        self.low_dim_normalizer = MinMaxNormalizer.from_state_dict(
            state["normalizers"]["low_dim"])
        if gripper not in GRIPPER_MODES:
            raise ConfigError(unknown_choice("gripper mode", gripper, GRIPPER_MODES))
        self.gripper_mode = gripper
        self._latch = GripperLatch() if gripper == "latch" and "gripper" in self.action_layout \
            else None
        self._seed = seed
        # Models that sample from encoded steps (DiffusionPolicyModel); a registered model
        # without `join_steps` / `sample_tokens` gets the whole history at every plan.
        self._per_step = hasattr(self.model, "join_steps") and hasattr(self.model,
                                                                        "sample_tokens")
        self.encode_on_observe = encode_on_observe and self._per_step
        check_box_guidance(box_guidance)
        if box_guidance != 1.0 and not (self.config.use_grasp_box and self._per_step):
            raise ConfigError(f"box guidance {box_guidance}: policy {where} "
                              f"({self.config.policy}) takes no grasp box to guide on")
        self.box_guidance = float(box_guidance)
        self._history: deque[dict] = deque(maxlen=self.config.n_obs_steps)
        self._generator = torch.Generator(self.device)
        self.reset()

    @classmethod
    def load(cls, path: str | Path, device: str | torch.device = "cpu",
             expect_policy: str | None = None, seed: int = 0,
             num_inference_steps: int | None = None,
             action_steps: int | None = None, gripper: str = "latch",
             encode_on_observe: bool = False, box_guidance: float = 1.0) -> Policy:
        return cls(checkpoint.load(path, expect_policy, map_location=device), device, seed,
                   num_inference_steps, action_steps, gripper, encode_on_observe,
                   box_guidance)

    @property
    def kind(self) -> str:
        return self.config.policy

    @property
    def n_action_steps(self) -> int:
        return self.config.n_action_steps

    def reset(self, seed: int | None = None) -> None:
        """Forget the observation history; reseed the sampler (rollouts are repeatable)."""
        self._history.clear()
        if self._latch is not None:
            self._latch.reset()
        self._generator.manual_seed(self._seed if seed is None else seed)

    def _features(self, obs: PolicyObservation) -> dict:
        cfg = self.config
        missing = [c for c in cfg.cameras if c not in obs.images]
        if missing:
            raise ConfigError(f"policy {self.path} needs cameras {list(cfg.cameras)}; the "
                              f"observation lacks {missing}")
        images = {c: torch.from_numpy(resize_image(obs.images[c], cfg.image_size))
                  for c in cfg.cameras}
        box = np.array(NO_BOX if obs.grasp_box is None else obs.grasp_box, dtype=np.float64)
        if box[5] > 0 and obs.class_names is not None:
            cls = int(round(box[0]))
            name = obs.class_names[cls] if 0 <= cls < len(obs.class_names) else None
            # A class this policy never saw is "no box" to it, not a random one-hot.
            box = np.array(NO_BOX) if name not in self.class_names else \
                np.array([self.class_names.index(name), *box[1:]])
        obb = None
        if cfg.box_angle:  # the class comes from `box`; only the angle is read from here
            obb = np.array(NO_OBB if obs.grasp_obb is None else obs.grasp_obb, np.float64)
            if obb.shape != (len(OBB_FIELDS),):
                raise ConfigError(f"grasp_obb must be ({len(OBB_FIELDS)},) {OBB_FIELDS}, "
                                  f"got shape {obb.shape}")
        n = len(self.class_names)
        return {"images": images, "low_dim": low_dim(obs.ee_pose, obs.gripper),
                "box": box_features(box, range(n), n, obb, self._strategies)}

    def observe(self, obs: PolicyObservation) -> None:
        """Push one step into the history without planning (while a chunk executes, the
        history must still advance every control step, as it did in training)."""
        feats = self._features(obs)
        if self.encode_on_observe:
            self._step_tokens(feats)
        if not self._history:
            for _ in range(self.config.n_obs_steps - 1):
                self._history.append(feats)
        self._history.append(feats)

    @torch.no_grad()
    def act(self, obs: PolicyObservation) -> np.ndarray:
        """Observe `obs` and plan: (n_action_steps, A) actions to execute from now on, in
        robot units, the first one for the current step."""
        self.observe(obs)
        return self.plan()[1]

    @torch.no_grad()
    def plan(self) -> tuple[np.ndarray, np.ndarray]:
        """For the current history: the whole predicted horizon (H, A), as predicted, and
        the chunk to execute, (n_action_steps, A), with the gripper rule applied (what
        act() returns; the app's policy runner plans with this too)."""
        horizon = self.predict_horizon()
        chunk = horizon[self.config.n_obs_steps - 1:][:self.n_action_steps].copy()
        if self._latch is not None:
            # In execution order: a chunk runs whole before the next plan.
            g = self.action_layout.index("gripper")
            for row in chunk:
                row[g] = self._latch(float(row[g]))
        return horizon, chunk

    @torch.no_grad()
    def predict_horizon(self) -> np.ndarray:
        """The whole predicted horizon (H, A) for the current history (for plotting)."""
        hist = list(self._history)
        if self._per_step and self.box_guidance != 1.0:
            steps = [self._step_tokens(h) for h in hist]  # (2, ...): with, without the box
            tokens = self.model.join_steps([t[:1] for t in steps])
            unconditional = self.model.join_steps([t[1:] for t in steps])
            actions = self.model.sample_tokens(tokens, self._generator, unconditional,
                                               self.box_guidance)[0]
        elif self._per_step:
            tokens = self.model.join_steps([self._step_tokens(h) for h in hist])
            actions = self.model.sample_tokens(tokens, self._generator)[0]
        else:
            actions = self.model.sample(self._batch(hist), self._generator)[0]
        return self.action_normalizer.unnormalize(actions.double().cpu()).numpy()

    def _batch(self, hist: list[dict]) -> dict:
        """Steps (oldest first) -> the model's (1, len(hist), ...) normalised batch."""
        cfg = self.config
        images = {c: center_crop(torch.stack([h["images"][c] for h in hist]).float()
                                 .div_(255.0), cfg.crop_size)[None].to(self.device)
                  for c in cfg.cameras}
        low = torch.from_numpy(np.stack([h["low_dim"] for h in hist]))[None]
        box = torch.from_numpy(np.stack([h["box"] for h in hist]))[None]
        return {"images": images,
                "low_dim": self.low_dim_normalizer.normalize(low).float().to(self.device),
                "box": box.to(self.device)}

    @torch.no_grad()
    def _step_tokens(self, step: dict) -> torch.Tensor:
        """One step's tokens, encoded on first use and kept in the step (the first
        observation of a rollout pads the history several times: encoded once)."""
        if "tokens" not in step:
            batch = self._batch([step])
            if self.box_guidance != 1.0:  # and "no box" beside it, in one encoder call
                batch = {"images": {c: v.expand(2, *v.shape[1:]) for c, v in
                                    batch["images"].items()},
                         "low_dim": batch["low_dim"].expand(2, *batch["low_dim"].shape[1:]),
                         "box": torch.cat([batch["box"], torch.zeros_like(batch["box"])])}
            step["tokens"] = self.model.encode(batch)
        return step["tokens"]
