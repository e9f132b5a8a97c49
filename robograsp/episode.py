"""The one episode loop in the twin: `robograsp collect` (the scripted expert), `robograsp
eval` (a policy) and the benchmarks all step an episode through `run_episode`.

Each control step (1 / fps of sim time) asks the actor for an action (`Action`: tool
position in the base frame, wrist yaw, gripper 0 open..1 closed), holds it for the step through the EE controller
(IK at 100 Hz), and watches success and grasps on every physics tick. The episode ends
`settle_seconds` after the task first succeeds (so a lift that does not hold is seen), or
at `max_seconds` of sim time.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from robograsp.actions import Action
from robograsp.control.ee_controller import EEController
from robograsp.control.ik import IKController
from robograsp.sim.twin import Twin
from robograsp.tasks.metrics import GraspMonitor, SuccessMonitor

# The action for control step i; called once per step.
Actor = Callable[[int], Action]


@dataclass(frozen=True)
class EpisodeOutcome:
    success: bool
    grasp_attempts: int
    grasp_successes: int
    steps: int
    duration_s: float  # sim time [s]


def run_episode(twin: Twin, ik: IKController, actor: Actor, *, fps: float,
                max_seconds: float, settle_seconds: float = 0.3) -> EpisodeOutcome:
    """Run `actor` on `twin` (already reset to its placement)."""
    dt = 1.0 / fps
    controller = EEController(twin, ik)
    success = SuccessMonitor(twin, twin.target)
    grasp = GraspMonitor(twin, twin.target)

    def on_tick(gripper: float) -> None:
        grasp.update(gripper)
        success.update()

    done_at: float | None = None
    steps = 0
    while twin.time < max_seconds:
        controller.run(actor(steps), dt, on_tick)
        steps += 1
        if success.success and done_at is None:
            done_at = twin.time
        if done_at is not None and twin.time - done_at >= settle_seconds:
            break
    grasp.close()
    return EpisodeOutcome(success.success, grasp.attempts, grasp.successes, steps,
                          float(twin.time))
