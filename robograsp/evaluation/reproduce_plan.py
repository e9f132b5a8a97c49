"""What `robograsp reproduce` runs at each preset: demos per target, detector and policy
settings, evaluation rollouts, and the paper's Table 1 for comparison.

Demo counts follow the paper's proportions (Table 1: PickBig 600 over 8 positions; PickCup
100 per main cup over 4 positions, few-shot cups 10 and 5; PickGoods 100 per item), scaled by
`demo_scale`, at least one demo per position.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from robograsp.errors import ConfigError, unknown_choice
from robograsp.policies.config import check_box_guidance
from robograsp.tasks.registry import get_task
from robograsp.tasks.spec import TargetSpec

# The paper's three tasks (Table 1), then the variants where the box must carry the target
# (no paper numbers: the paper has no such rows).
PAPER_TASKS = ("pick_big", "pick_cup", "pick_goods")
TASKS = (*PAPER_TASKS, "pick_big_confusers", "pick_goods_shuffled", "pick_cup_yaw")
MODELS = ("dp", "robograsp")
MODEL_LABEL = {"dp": "DP", "robograsp": "RoboGrasp"}

# Table 1 of the paper (real robot): target -> model -> (TSR %, GSR %), for PAPER_TASKS.
PAPER_TABLE1: dict[str, dict[str, tuple[float, float]]] = {
    "big_block": {"dp": (67.5, 66.25), "robograsp": (97.5, 96.25)},
    "grey_mug": {"dp": (95.0, 80.0), "robograsp": (100.0, 100.0)},
    "blue_plastic_cup": {"dp": (87.5, 85.0), "robograsp": (92.5, 92.5)},
    "red_paper_cup": {"dp": (95.0, 70.0), "robograsp": (100.0, 100.0)},
    "blue_plastic_cup_fewshot": {"dp": (60.0, 55.0), "robograsp": (100.0, 95.0)},
    "green_mug": {"dp": (70.0, 60.0), "robograsp": (100.0, 100.0)},
    "chocolate_bar": {"dp": (0.0, 0.0), "robograsp": (100.0, 98.0)},
    "biscuit_pack": {"dp": (0.0, 0.0), "robograsp": (0.0, 0.0)},
    "mnm_box": {"dp": (0.0, 0.0), "robograsp": (4.0, 4.0)},
    "tissue_pack": {"dp": (89.5, 86.0), "robograsp": (100.0, 100.0)},
}


@dataclass(frozen=True)
class ReproducePreset:
    """demo_scale: fraction of the paper's demos; policy_preset / policy_steps: `robograsp
    train` preset and step budget (None: the preset's); precision / channels_last: its
    `--precision` and `--channels-last`; train_seeds: training runs per model and task
    (seeds 0..n-1; rows pool them); detector_*: `detector train` settings (None: its
    defaults; detector_task_epochs overrides the epochs per task); eval_seen /
    eval_held_out: rollouts per target and training seed on each placement split (the
    runs of seed k meet the placements of evaluation seed 1000 + k, DP and RoboGrasp the
    same ones); parallel: how many train / eval subprocesses run at once (1 torch thread
    each); box_conditioning: RoboGrasp's `train --box-conditioning` (sum: the paper's);
    box_angle: on wrist-yaw tasks (`reads_angle`), RoboGrasp also reads the box's angle
    (`train --box-angle`), so their detector is an oriented one (`detector export --obb`)
    and its labels carry `grasp_obb_pred`; box_grasp_type: RoboGrasp also reads the grasp
    strategy of the box's class on every task (`train --box-grasp-type`); box_guidance:
    RoboGrasp's rollouts sample with classifier-free guidance of this weight on the box
    (`eval --box-guidance`; 1: as trained)."""

    name: str
    demo_scale: float
    policy_preset: str
    policy_steps: int | None
    detector_frames: int
    detector_epochs: int | None
    detector_imgsz: int | None
    max_seconds: float
    parallel: int
    train_seeds: int
    eval_seen: int
    eval_held_out: int
    precision: str = "fp32"
    channels_last: bool = False
    detector_task_epochs: tuple[tuple[str, int], ...] = ()
    box_conditioning: str = "sum"
    box_angle: bool = False
    box_grasp_type: bool = False
    box_guidance: float = 1.0

    def __post_init__(self) -> None:
        check_box_guidance(self.box_guidance)

    def reads_angle(self, task: str) -> bool:
        """RoboGrasp reads the box's angle on `task`: box_angle, on a wrist-yaw task (a
        top-down grasp has no angle to take)."""
        return self.box_angle and "yaw" in get_task(task).action_layout

    def detector_epochs_for(self, task: str) -> int | None:
        return dict(self.detector_task_epochs).get(task, self.detector_epochs)


PRESETS: dict[str, ReproducePreset] = {
    # CI: every stage runs, on a handful of episodes; the numbers mean nothing.
    "quick": ReproducePreset("quick", 0.005, "quick", 20, 24, 1, 96, 1.5, 2, train_seeds=2,
                             eval_seen=1, eval_held_out=1),
    # Two CPU cores in under two hours (see docs/results/): 2 training seeds per model,
    # 20 held-out and 8 seen rollouts per target and model. What it trades for the time:
    # 1000 policy steps (the committed 1-seed run used 1500), bf16 autocast with NHWC
    # convolutions where the CPU has native bf16 (2.0x a step with AMX; `auto` falls back to
    # fp32 elsewhere, where bf16 is emulated and 10x slower), 12 detector epochs on PickBig
    # (mAP50 passes 0.98 by epoch 7 there; PickCup keeps 25, it needs 21: docs/benchmarks.md).
    "cpu": ReproducePreset("cpu", 0.1, "cpu", 1000, 400, None, None, 15.0, 2, train_seeds=2,
                           eval_seen=4, eval_held_out=10, precision="auto",
                           channels_last=True, detector_task_epochs=(("pick_big", 12),)),
    # The paper's data and model sizes, for a GPU.
    "paper": ReproducePreset("paper", 1.0, "paper", None, 500, None, None, 15.0, 1,
                             train_seeds=2, eval_seen=10, eval_held_out=10),
}


def get_preset(name: str) -> ReproducePreset:
    if name not in PRESETS:
        raise ConfigError(unknown_choice("preset", name, tuple(PRESETS)))
    return PRESETS[name]


def demos_for(target: TargetSpec, preset: ReproducePreset) -> int:
    return max(len(target.layouts), math.ceil(target.paper_demos * preset.demo_scale - 1e-9))


def eval_episodes_for(split: str, preset: ReproducePreset) -> int:
    """Rollouts per target, model and training seed on placement split `split`."""
    return {"seen": preset.eval_seen, "held-out": preset.eval_held_out}[split]


def paper_numbers(task: str, target: str, model: str) -> tuple[float, float] | None:
    """The paper's (TSR, GSR) for a row, or None (variants and targets it has no row for)."""
    return PAPER_TABLE1.get(target, {}).get(model) if task in PAPER_TASKS else None


def uses_detector(task: str) -> bool:
    """PickGoods is prompted: its grasp box is the operator's prompt, no detector needed."""
    return not get_task(task).prompted
