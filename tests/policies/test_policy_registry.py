"""A third policy from an installed package (robograsp/policies/registry.py): one module and
an entry point, and `robograsp train`, the checkpoint, `robograsp eval`, the run-time
`Policy` and the app's Jobs panel all take it like DP and RoboGrasp."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from robograsp.errors import ConfigError
from robograsp.policies.config import PolicyConfig
from robograsp.policies.policy import Policy, PolicyObservation
from robograsp.policies.registry import PolicyKind, get_policy, policy_names, register_policy

REPO = Path(__file__).resolve().parents[2]

# Behaviour cloning with an MLP head on the project's observation encoder: a deterministic
# policy, nothing like DP's diffusion, through the same interface.
PLUGIN = '''
import torch
import torch.nn.functional as F
from torch import nn

from robograsp.policies.encoders import ObservationEncoder
from robograsp.policies.registry import PolicyKind


class MLPPolicy(nn.Module):
    def __init__(self, cfg, box_dim, action_dim, backbone_weights):
        super().__init__()
        self.cfg, self.action_dim = cfg, action_dim
        self.obs_encoder = ObservationEncoder(cfg, box_dim, backbone_weights)
        self.head = nn.Sequential(nn.Linear(cfg.n_obs_steps * cfg.n_emb, 128), nn.GELU(),
                                  nn.Linear(128, cfg.horizon * action_dim))

    def _predict(self, batch):
        tokens = self.obs_encoder(batch["images"], batch["low_dim"], batch["box"])
        return self.head(tokens.flatten(1)).reshape(-1, self.cfg.horizon, self.action_dim)

    def forward(self, batch, generator=None):
        return F.mse_loss(self._predict(batch), batch["action"])

    @torch.no_grad()
    def sample(self, batch, generator=None):
        return self._predict(batch).clamp(-1.0, 1.0)


KIND = PolicyKind("lab_mlp", MLPPolicy, uses_box=True, help="MLP behaviour cloning")
'''


def _install(root: Path) -> dict[str, str]:
    """What `pip install` leaves on sys.path for a package with one entry point."""
    root.mkdir()
    (root / "lab_mlp_plugin.py").write_text(PLUGIN)
    info = root / "lab_mlp_plugin-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: lab_mlp_plugin\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text("[robograsp.policies]\nlab_mlp = lab_mlp_plugin:KIND\n")
    return {**os.environ, "OMP_NUM_THREADS": "1",
            "PYTHONPATH": os.pathsep.join([str(root), str(REPO)])}


def _run(args: list[str], env: dict[str, str]) -> dict:
    proc = subprocess.run([sys.executable, "-m", "robograsp.cli", *args], cwd=REPO, env=env,
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


def test_a_policy_from_an_installed_package_trains_evaluates_and_runs(
        two_episodes: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    env = _install(tmp_path / "site")
    run = tmp_path / "run"
    trained = _run(["train", "--policy", "lab_mlp", "--data", str(two_episodes), "--preset",
                    "quick", "--steps", "20", "--threads", "1", "--out", str(run), "--json"],
                   env)
    assert trained["policy"] == "lab_mlp" and trained["steps"] == 20
    assert (run / "checkpoints" / "last.pt").is_file()
    report = _run(["eval", "--checkpoint", str(run), "--task", "pick_big", "--episodes", "1",
                   "--max-seconds", "1.0", "--json"], env)
    assert report["policy"] == "lab_mlp" and report["episodes"] == 1 and not report["errors"]
    assert report["box_source"] == "gt"  # it reads a box: with no detector, the twin's

    # In this process (the app's): the package on the path, the Jobs panel's list and the
    # run-time Policy find it by its name alone.
    monkeypatch.syspath_prepend(str(tmp_path / "site"))
    assert "lab_mlp" in policy_names()
    policy = Policy.load(run)
    assert policy.kind == "lab_mlp" and policy.config.use_grasp_box
    rng = np.random.default_rng(0)
    obs = PolicyObservation(
        {c: rng.integers(0, 255, (240, 320, 3), dtype=np.uint8) for c in policy.config.cameras},
        np.array([0.4, 0.0, 0.2, 1.0, 0.0, 0.0, 0.0]), 0.0,
        np.array([0.4, 0.4, 0.6, 0.6, 0.0, 1.0]), tuple(policy.class_names))
    actions = policy.act(obs)
    assert actions.shape == (policy.n_action_steps, 4) and np.all(np.isfinite(actions))


def test_unknown_and_clashing_policies_are_refused_by_name() -> None:
    with pytest.raises(ConfigError, match=r"policy 'act'.*dp.*robograsp"):
        PolicyConfig(policy="act")
    with pytest.raises(ConfigError, match="registered already"):
        register_policy(PolicyKind("dp", lambda *a: None, uses_box=False))  # type: ignore[arg-type, return-value]
    assert get_policy("robograsp").uses_box and not get_policy("dp").uses_box
