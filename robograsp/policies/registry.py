"""Policies by name: `robograsp train --policy NAME`, checkpoints, `robograsp eval`,
`robograsp reproduce`, and the app's Jobs and Policy run panels all find a policy here.

Built in: `dp` (Diffusion Policy) and `robograsp` (DP plus the grasp-box input), one
network (model.py). A third policy is one package of its own: a model with the interface
below and a `PolicyKind` naming it, registered by an entry point in the group
`robograsp.policies` (whose object is the `PolicyKind`) or by `register_policy` before the
CLI runs; the trainer, checkpoints, evaluation and the app then take it like the built-ins
(docs/policies.md, "Adding a policy").

The interface a model meets (an `nn.Module`; batches in the DatasetBatch layout of
dataset.py, normalised):
- `model(batch, generator=None)`: the training loss, a scalar tensor;
- `model.sample(batch, generator=None)`: (B, horizon, action_dim) normalised actions;
built as `build(policy_config, box_dim, action_dim, backbone_weights)`.
"""

from __future__ import annotations

import importlib
import importlib.metadata
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from robograsp.errors import ConfigError, unknown_choice

if TYPE_CHECKING:
    from torch import nn

    from robograsp.policies.config import PolicyConfig

GROUP = "robograsp.policies"

ModelFactory = Callable[["PolicyConfig", int, int, "Path | None"], "nn.Module"]


@dataclass(frozen=True)
class PolicyKind:
    """name: `--policy NAME`; model: the model factory, or "module:attribute" naming it
    (imported when first built, so listing policies imports no torch); uses_box: whether
    the model reads the grasp box (where a rollout's box comes from follows it:
    robograsp/box_sources.py); help: one line for listings."""

    name: str
    model: ModelFactory | str
    uses_box: bool
    help: str = ""

    def build(self, cfg: PolicyConfig, box_dim: int, action_dim: int,
              backbone_weights: Path | None) -> nn.Module:
        factory = self.model
        if isinstance(factory, str):
            module, _, attr = factory.partition(":")
            factory = getattr(importlib.import_module(module), attr)
        return factory(cfg, box_dim, action_dim, backbone_weights)


_KINDS: dict[str, PolicyKind] = {}


def register_policy(kind: PolicyKind) -> None:
    if not kind.name or not kind.name.replace("-", "").replace("_", "").isalnum():
        raise ConfigError(f"policy name {kind.name!r}: use letters, digits, '-' and '_'")
    known = _KINDS.get(kind.name)
    if known is not None and known.model != kind.model:
        raise ConfigError(f"policy {kind.name!r} is registered already")
    _KINDS[kind.name] = kind


def _entry_points() -> dict[str, importlib.metadata.EntryPoint]:
    return {ep.name: ep for ep in importlib.metadata.entry_points(group=GROUP)}


def policy_names() -> tuple[str, ...]:
    return tuple(sorted({*_KINDS, *_entry_points()}))


def get_policy(name: str) -> PolicyKind:
    kind = _KINDS.get(name)
    if kind is not None:
        return kind
    ep = _entry_points().get(name)
    if ep is None:
        raise ConfigError(unknown_choice("policy", name, policy_names()))
    try:
        loaded = ep.load()
    except Exception as exc:  # noqa: BLE001 - a broken plug-in is named, not a traceback
        raise ConfigError(f"policy {name!r} (entry point {ep.value}) failed to load: "
                          f"{exc}") from exc
    if not isinstance(loaded, PolicyKind) or loaded.name != name:
        raise ConfigError(f"policy {name!r} (entry point {ep.value}) is not a PolicyKind "
                          f"named {name!r}")
    register_policy(loaded)
    return loaded


# --- built-ins: one network, with and without the box (model.py) ------------------------
_DIFFUSION = "robograsp.policies.model:DiffusionPolicyModel"
register_policy(PolicyKind("dp", _DIFFUSION, uses_box=False,
                           help="Diffusion Policy (transformer, DDIM)"))
register_policy(PolicyKind("robograsp", _DIFFUSION, uses_box=True,
                           help="Diffusion Policy conditioned on the grasp box"))
