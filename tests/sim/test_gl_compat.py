"""Rendering with MuJoCo, then using torch features that load Triton, must not crash."""

from __future__ import annotations

import subprocess
import sys

SCRIPT = """
import numpy as np
import robograsp
from robograsp.sim.robot_spec import load_robot_spec
from robograsp.sim.twin import Twin
from robograsp.tasks.registry import get_task
task = get_task("pick_big")
twin = Twin(load_robot_spec("rg6"), task, None, task.placement(None, 0, np.random.default_rng(0)))
assert twin.render("front").mean() > 10
import torch
torch.use_deterministic_algorithms(True, warn_only=True)  # imports torch._inductor
print(torch.nn.Conv2d(3, 4, 3)(torch.ones(1, 3, 8, 8)).shape)
"""


def test_render_then_torch_inductor_does_not_segfault() -> None:
    proc = subprocess.run([sys.executable, "-c", SCRIPT], capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "torch.Size([1, 4, 6, 6])" in proc.stdout
