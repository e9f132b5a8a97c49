"""Min-max normalisation to [-1, 1], fitted on the training set and saved in the checkpoint.

A dimension that is constant in the training data (e.g. the gripper of a task that never
closes it in one field) maps to 0 instead of dividing by ~0.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from robograsp.errors import ConfigError

RANGE_EPS = 1e-4


@dataclass
class MinMaxNormalizer:
    """x -> scale * x + offset, per trailing dimension."""

    low: np.ndarray
    high: np.ndarray

    @classmethod
    def fit(cls, data: np.ndarray) -> MinMaxNormalizer:
        data = np.asarray(data, dtype=np.float64)
        if data.ndim != 2 or data.shape[0] == 0:
            raise ConfigError(f"normaliser: need a non-empty (N, D) array, got {data.shape}")
        if not np.isfinite(data).all():
            raise ConfigError("normaliser: training data contains NaN or Inf")
        return cls(data.min(axis=0), data.max(axis=0))

    @property
    def dim(self) -> int:
        return int(self.low.shape[0])

    def _scale_offset(self) -> tuple[np.ndarray, np.ndarray]:
        span = self.high - self.low
        constant = span < RANGE_EPS
        span = np.where(constant, 2.0, span)
        scale = 2.0 / span
        offset = np.where(constant, -(self.high + self.low) / 2.0 * scale,
                          -1.0 - self.low * scale)
        return scale, offset

    def normalize(self, x: np.ndarray | torch.Tensor) -> np.ndarray | torch.Tensor:
        scale, offset = self._scale_offset()
        if isinstance(x, torch.Tensor):
            return x * torch.as_tensor(scale, dtype=x.dtype, device=x.device) \
                + torch.as_tensor(offset, dtype=x.dtype, device=x.device)
        return np.asarray(x) * scale + offset

    def unnormalize(self, y: np.ndarray | torch.Tensor) -> np.ndarray | torch.Tensor:
        scale, offset = self._scale_offset()
        if isinstance(y, torch.Tensor):
            return (y - torch.as_tensor(offset, dtype=y.dtype, device=y.device)) \
                / torch.as_tensor(scale, dtype=y.dtype, device=y.device)
        return (np.asarray(y) - offset) / scale

    def state_dict(self) -> dict[str, list[float]]:
        return {"low": self.low.tolist(), "high": self.high.tolist()}

    @classmethod
    def from_state_dict(cls, state: dict[str, list[float]]) -> MinMaxNormalizer:
        return cls(np.asarray(state["low"], dtype=np.float64),
                   np.asarray(state["high"], dtype=np.float64))
