"""One closed-loop policy rollout in the twin, run exactly as it would run on the arm.

Every control step (the policy's training rate, e.g. 10 Hz) the cameras are rendered and
the observation is pushed into the policy's history; whenever the queue of planned actions
is empty the policy is asked for a new chunk and its first `n_action_steps` are executed,
each held for one control period through the same EE controller the expert used. The
grasp box a RoboGrasp policy sees comes from the live detector on the front camera, under
the same class rule as labelling (`box_classes`: any class of the task, never filtered to
the true target), or, for prompted tasks, from the prompt given at the start: a box drawn
around the target the way an operator drags one on the dashboard (loose, off-centre,
`robograsp.prompt.draw_like_an_operator`, seeded by the rollout's seed), never the exact
ground-truth box.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from robograsp.actions import Action
from robograsp.box_sources import resolve
from robograsp.control.ik import IKController
from robograsp.data.schema import NO_BOX
from robograsp.detection.detector import GraspDetector, box_classes
from robograsp.episode import run_episode
from robograsp.errors import ConfigError
from robograsp.policies.policy import Policy, PolicyObservation
from robograsp.prompt import draw_like_an_operator
from robograsp.sim.scene import FRONT_CAMERA
from robograsp.sim.twin import Twin
from robograsp.tasks.spec import LIFT_HEIGHT

PROMPT_STREAM = 0x960B  # the operator's drawing has its own stream, apart from the policy's


@dataclass
class RolloutResult:
    success: bool
    grasp_attempts: int
    grasp_successes: int
    duration_s: float
    steps: int
    box_source: str
    detections: int = 0  # steps where the detector returned a box
    wrong_object: str | None = None  # a non-target object lifted >= LIFT_HEIGHT, if any
    prompt: list[float] | None = None  # the drawn prompt's grasp box (prompted tasks)
    error: str | None = None
    frames: list[np.ndarray] = field(default_factory=list, repr=False)


def box_source_for(policy: Policy, twin: Twin, detector: GraspDetector | None) -> str:
    """Where a rollout's grasp box comes from (`box_sources.resolve`): a prompted task is
    always prompted (the rollout draws one), else the live detector; the simulator's
    ground truth only when no detector is given."""
    return resolve(policy.config.use_grasp_box, twin.task.prompted, detector is not None,
                   ground_truth=True)


def run_rollout(policy: Policy, twin: Twin, ik: IKController, *, fps: float,
                max_seconds: float, detector: GraspDetector | None = None,
                settle_seconds: float = 0.3, seed: int = 0, record_frames: bool = False,
                on_frame: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None
                ) -> RolloutResult:
    """Run `policy` on `twin` (already reset to its placement) until the task succeeds and
    settles, or `max_seconds` of sim time pass."""
    policy.reset(seed)
    source = box_source_for(policy, twin, detector)
    angle = policy.config.box_angle
    if angle and source == "detector" and detector is not None and not detector.oriented:
        raise ConfigError(f"policy {policy.path} reads the grasp box's angle; the detector "
                          "predicts axis-aligned boxes (train one on `detector export --obb`)")
    class_names = twin.task.class_names
    prompt: np.ndarray | None = None
    allowed = (box_classes(twin.task.prompted, twin.target, class_names, detector.names)
               if detector is not None else [])
    # A lifted object that is not the target: the box (or its absence) misled the policy.
    others = [o for o in twin.task.target(twin.target).present if o != twin.target]
    others_z0 = {o: float(twin.object_pose(o).pos[2]) for o in others}
    queue: deque[np.ndarray] = deque()
    result = RolloutResult(False, 0, 0, 0.0, 0, source)

    def act(_step: int) -> Action:
        nonlocal prompt
        images = {c: twin.render(c) for c in policy.config.cameras}
        obb: np.ndarray | None = None  # the oriented box, for a policy that reads the angle
        if source == "detector":
            assert detector is not None
            front = images[FRONT_CAMERA]
            if angle:
                boxes, obbs = detector.detect_oriented([front], allowed)
                box, obb = boxes[0], obbs[0]
            else:
                box = detector.detect([front], allowed)[0]
            box_names: tuple[str, ...] = detector.names
            result.detections += int(box[5] > 0)
        elif source == "prompt":
            if prompt is None:  # drawn once, on the first front image, as an operator would
                h, w = images[FRONT_CAMERA].shape[:2]
                drawn = draw_like_an_operator(
                    twin.grasp_box(twin.target), class_names.index(twin.target), w, h,
                    np.random.default_rng([PROMPT_STREAM, seed]))
                prompt = np.asarray(drawn.grasp_box(), dtype=np.float64)
                result.prompt = [round(float(v), 5) for v in prompt]
            box, box_names = prompt, class_names
        elif source == "gt":
            box, box_names = twin.grasp_box(twin.target), class_names
            obb = twin.grasp_obb(twin.target) if angle else None
        else:
            box, box_names = np.asarray(NO_BOX), class_names
        obs = PolicyObservation(images, twin.ee_pose().as_array(), twin.gripper_closure(),
                                box, box_names, obb)
        if queue:
            policy.observe(obs)
        else:
            queue.extend(policy.act(obs))
        action = queue.popleft()
        if record_frames:
            frame = images[FRONT_CAMERA]
            result.frames.append(on_frame(frame, box) if on_frame else frame)
        return Action.from_vector(policy.action_layout, action)

    out = run_episode(twin, ik, act, fps=fps, max_seconds=max_seconds,
                      settle_seconds=settle_seconds)
    result.wrong_object = next((o for o in others if float(twin.object_pose(o).pos[2])
                                - others_z0[o] >= LIFT_HEIGHT), None)
    result.success, result.steps, result.duration_s = out.success, out.steps, out.duration_s
    result.grasp_attempts, result.grasp_successes = out.grasp_attempts, out.grasp_successes
    return result
