"""Closed-loop policy runs from the app: the policy as one more source of the control loop.

    camera rig snapshot ─► PolicyObservation ─► Policy (own thread, at policy.fps)
        └─ action queue: one action per policy period, in the task's layout
           ([x, y, z, gripper], or [x, y, z, yaw, gripper]: robograsp/actions.py)
    runner ─► loop.set_plan(Plan) ─► ControlLoop tick (200 Hz) ─► safety filter ─► IK ─► robot

The runner mirrors robograsp.evaluation.rollout.run_rollout in real time: every policy
period it observes the newest snapshot; when the queue of planned actions is empty it plans
a chunk; each action is held for one period. Inference runs on the runner's thread; the
control loop is handed only the current action (a `Plan`: a few numbers, which cross to
the loop's process through shared memory), so a slow policy lowers its own rate and never
delays the loop, and an action older than one period plus the safety filter's `stale_after`
holds the arm (the watchdog applies to policy output as to the headset).

Take-over: when the headset clutch or the gizmo drives during a run, the loop stops
following that plan on the same tick and the runner shows `operator`; releasing leaves it
there (the arm holds) until `resume()`, which starts a new plan generation. The history
keeps advancing meanwhile; resuming plans a fresh chunk.
With `record`, the run is recorded as an episode with source="policy" and per-step human
marks (/action_human).
"""

from __future__ import annotations

import threading
import time
from collections import deque
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from robograsp.actions import Action
from robograsp.box_sources import CHOICES, resolve
from robograsp.data.schema import NO_BOX
from robograsp.errors import ConfigError, RoboGraspError
from robograsp.geometry import FloatArray
from robograsp.policies import checkpoint
from robograsp.policies.config import check_box_guidance
from robograsp.sim.observe import Observation
from robograsp.sim.scene import FRONT_CAMERA
from teleop_app.control.loop import Plan
from teleop_app.timing import FixedRate

if TYPE_CHECKING:
    from robograsp.detection.detector import GraspDetector
    from robograsp.policies.policy import Policy, PolicyObservation
    from teleop_app.control.loop import ControlLoop
    from teleop_app.control.process import LoopProcess
    from teleop_app.devices.rig import CameraRig
    from teleop_app.devices.robot import Robot
    from teleop_app.perception.live_detector import LiveDetector
    from teleop_app.recording.session import RecordingSession

BOX_SOURCES = CHOICES  # robograsp/box_sources.py
STATES = ("idle", "loading", "policy", "operator", "stopped", "error")
ACTIVE = ("loading", "policy", "operator")
SNAPSHOT_MAX_AGE = 1.0  # [s] of rig time: an older snapshot is not observed
MAX_BOX_GUIDANCE = 20.0  # the bound `robograsp eval --box-guidance` has as a dashboard job


class PolicyRunError(RoboGraspError):
    """A policy run cannot start, or an action on it is not possible now."""


@dataclass(frozen=True)
class RunConfig:
    """One run. checkpoint: a run folder or .pt file; box: where the grasp box comes from
    ("auto": prompt box if drawn, else the live detector, else the twin's ground truth;
    none for a DP policy); detector: weights of a detector for this run (instead of the
    app's live detector); record: record the run as a source="policy" episode;
    max_seconds: stop (and save) after this long; num_threads: torch threads;
    box_guidance: classifier-free guidance weight on the box (RoboGrasp: 1 samples as
    trained, 2 is what `robograsp eval --box-guidance 2` measured; docs/policies.md)."""

    checkpoint: Path
    box: str = "auto"
    detector: Path | None = None
    record: bool = False
    max_seconds: float | None = None
    device: str = "cpu"
    num_threads: int = 1
    seed: int = 0
    box_guidance: float = 1.0

    def __post_init__(self) -> None:
        check_box_guidance(self.box_guidance, MAX_BOX_GUIDANCE)
        if self.box not in BOX_SOURCES:
            raise ConfigError(f"box source {self.box!r} unknown; choose from "
                              f"{', '.join(BOX_SOURCES)}")
        if self.detector is not None and not Path(self.detector).is_file():
            raise ConfigError(f"detector weights not found: {self.detector}")
        if self.max_seconds is not None and self.max_seconds <= 0:
            raise ConfigError(f"max_seconds must be > 0, got {self.max_seconds}")
        if self.num_threads < 1:
            raise ConfigError(f"num_threads must be >= 1, got {self.num_threads}")
        checkpoint.resolve(self.checkpoint)  # CheckpointError naming the path


@dataclass(frozen=True)
class _Action:
    pos: FloatArray
    gripper: float
    stamp: float  # time.monotonic() when it became current [s]
    yaw: float = 0.0


class PolicyRunner:
    """Start / stop / resume policy runs on the app's robot (one at a time).

    Its collaborators: the recording session (a recorded run is one more episode; the
    prompt box; the status line), the control loop the policy's plan goes to (and whose
    clutch or gizmo takes over), the robot (its kind and twin: ground-truth boxes exist
    only on the twin), the cameras and the app's live detector."""

    def __init__(self, session: RecordingSession, loop: ControlLoop | LoopProcess,
                 robot: Robot, rig: CameraRig,
                 live: LiveDetector | None) -> None:
        self.session, self.loop, self.robot, self.rig, self.live = (
            session, loop, robot, rig, live)
        self._lock = threading.RLock()  # the state property syncs under it, from inside too
        self._state = "idle"
        self._action: _Action | None = None
        self._period = 0.1
        self._thread: threading.Thread | None = None
        self._running = threading.Event()
        self._config: RunConfig | None = None
        self._outcome = "auto"  # what a recorded run is saved as (Stop's argument)
        self._queue_reset = False  # Resume: drop the plan made before the take-over
        self._generation = 0  # of the plan handed to the loop; a resume starts a new one
        self.policy: Policy | None = None
        self.horizon: np.ndarray | None = None  # (H, A) the newest predicted horizon
        self.chunk: np.ndarray | None = None  # (n_action_steps, A) being executed
        self.box: np.ndarray = np.asarray(NO_BOX, dtype=np.float64)  # the box in use
        self.box_names: tuple[str, ...] = ()
        self.obb: np.ndarray | None = None  # the oriented box fed with it (box_angle), or None
        self.box_source = "none"
        self.error: str | None = None
        self.saved: Path | None = None
        self.steps = 0  # policy periods observed
        self.policy_steps = 0  # periods whose action came from the policy
        self.takeovers = 0
        self.infer_ms = 0.0

    # --- state --------------------------------------------------------------------------
    @property
    def state(self) -> str:
        self._sync_takeover()
        return self._state

    @property
    def active(self) -> bool:
        return self.state in ACTIVE

    def human_step(self) -> bool:
        """Recorder hook: is the operator in control right now (taken over)?"""
        return self.state == "operator"

    # --- the control loop's side --------------------------------------------------------
    def _sync_takeover(self) -> None:
        """The loop latches a take-over the tick it happens (it then ignores the plan);
        this brings the run's state up to it whenever anyone looks."""
        with self._lock:
            if self._state == "policy" and self.loop.taken_over(self._generation):
                self._state = "operator"
                self._action = None
                self.takeovers += 1

    def _publish(self) -> None:
        """Hand the loop the current action (call with the lock held)."""
        action = self._action
        if self._state not in ("policy", "operator"):
            self.loop.set_plan(None)
            return
        self.loop.set_plan(Plan(
            None if action is None else action.pos,
            0.0 if action is None else action.gripper,
            0.0 if action is None else action.stamp, self._period, self._generation,
            0.0 if action is None else action.yaw))

    # --- lifecycle ----------------------------------------------------------------------
    def start(self, config: RunConfig) -> None:
        """Load the policy and run it on its own thread (returns at once)."""
        with self._lock:
            if self.active:
                raise PolicyRunError("a policy run is going on; stop it first")
            if config.record and self.session.recording:
                raise PolicyRunError("an episode is being recorded; stop or discard it "
                                     "before recording a policy run")
            self._finish_thread()
            self._config = config
            self._state = "loading"
            self._action = None
            self.error = None
            self.saved = None
            self.horizon = self.chunk = None
            self.steps = self.policy_steps = self.takeovers = 0
            self._outcome = "auto"
            self._running.set()
            self._thread = threading.Thread(target=self._run, args=(config,),
                                            name="policy-run", daemon=True)
            self._thread.start()

    def stop(self, outcome: str = "auto") -> Path | None:
        """End the run; a recorded run is saved with `outcome`. Returns the episode path."""
        self._outcome = outcome
        self._running.clear()
        self._finish_thread()
        return self.saved

    def resume(self) -> None:
        """Hand control back to the policy after a take-over (the operator's button)."""
        with self._lock:
            self._sync_takeover()
            if self._state != "operator":
                raise PolicyRunError(f"nothing to resume: the run is {self._state}")
            if self.loop.engaged:
                raise PolicyRunError("release the headset clutch before resuming")
            self._queue_reset = True
            self._action = None
            self._state = "policy"
            self._generation += 1
            self._publish()

    def _finish_thread(self) -> None:
        thread = self._thread
        if thread is not None and thread is not threading.current_thread():
            thread.join(timeout=30.0)
        self._thread = None

    # --- the runner thread --------------------------------------------------------------
    def _run(self, config: RunConfig) -> None:
        session = self.session
        recording = False
        try:
            # torch and the policy load with the first run, not with the app: most sessions
            # only teleoperate, and `teleop-app` starts about 2.5 s sooner without them.
            import torch

            from robograsp.policies.policy import Policy

            torch.set_num_threads(config.num_threads)
            # Frames are encoded as they come, while the chunk executes: the arm then waits
            # between chunks only for the newest frame and the sampler.
            policy = Policy.load(config.checkpoint, device=config.device, seed=config.seed,
                                 encode_on_observe=True, box_guidance=config.box_guidance)
            layout = self.robot.twin.task.action_layout
            if tuple(policy.action_layout) != layout:
                raise PolicyRunError(f"{config.checkpoint}: the policy's action layout "
                                     f"{list(policy.action_layout)} is not this task's "
                                     f"{list(layout)}")
            detector = self._load_detector(config.detector)
            self.policy = policy
            self.box_source = self._box_source(policy, config, detector)
            self._period = 1.0 / policy.fps
            policy.reset(config.seed)
            if config.record:
                session.start_recording(source="policy", human=self.human_step)
                recording = True
            with self._lock:
                self._state = "policy"
                self._generation += 1
                self._publish()
            self._loop(policy, detector, config)
            with self._lock:
                self._state = "stopped"
        except Exception as exc:  # noqa: BLE001 - shown on the dashboard, never fatal
            with self._lock:
                self._state = "error"
            self.error = f"policy run: {exc}"
            session.notify(self.error)
        finally:
            with self._lock:
                self._action = None
                self._publish()  # stopped or error: the loop forgets the plan
            if recording:
                self._save()

    def _save(self) -> None:
        try:
            self.saved = self.session.stop_and_save(self._outcome)
        except RoboGraspError as exc:
            self.error = f"saving the policy run: {exc}"
            self.session.notify(self.error)

    def _loop(self, policy: Policy, detector: GraspDetector | None, config: RunConfig) -> None:
        rate = FixedRate(policy.fps)
        queue: deque[np.ndarray] = deque()
        started = time.monotonic()
        self._queue_reset = False
        last_stamp: float | None = None
        while self._running.is_set():
            if config.max_seconds is not None and time.monotonic() - started > config.max_seconds:
                break
            snapshot = self.rig.latest()
            if snapshot is None or (last_stamp is not None and
                                    snapshot.timestamp - last_stamp > SNAPSHOT_MAX_AGE):
                rate.sleep()
                continue
            last_stamp = snapshot.timestamp
            obs = self._observation(policy, snapshot, detector)
            self._sync_takeover()
            if self._queue_reset or self._state == "operator":
                queue.clear()
                self._queue_reset = False
            if self._state == "operator" or queue:
                policy.observe(obs)  # the history advances every period, as in training
            else:
                t0 = time.perf_counter()
                policy.observe(obs)
                horizon, chunk = policy.plan()  # the gripper rule applied, as in eval
                self.infer_ms = (time.perf_counter() - t0) * 1000.0
                self.horizon, self.chunk = horizon, chunk
                queue.extend(chunk)
            self.steps += 1
            with self._lock:
                if self._state == "policy" and queue:
                    action = Action.from_vector(policy.action_layout, queue.popleft())
                    self._action = _Action(action.position, action.gripper,
                                           time.monotonic(), action.yaw)
                    self._publish()
                    self.policy_steps += 1
            rate.sleep()

    # --- observation and grasp box ------------------------------------------------------
    def _load_detector(self, weights: Path | None) -> GraspDetector | None:
        if weights is None:
            return None
        from robograsp.detection.detector import GraspDetector

        return GraspDetector(weights)

    def _box_source(self, policy: Policy, config: RunConfig,
                    detector: GraspDetector | None) -> str:
        source = self._pick_box_source(policy, config, detector)
        if policy.config.box_angle and source == "detector":
            # The box comes from this run's detector, else the app's live one: either must
            # give rotated boxes to a policy that reads their angle.
            if detector is None and self.live is not None and not self.live.oriented:
                raise PolicyRunError(f"policy {policy.path} reads the grasp box's angle; the "
                                     "app's live detector predicts axis-aligned boxes: give "
                                     "this run oriented detector weights")
            if detector is not None and not detector.oriented:
                raise PolicyRunError(f"policy {policy.path} reads the grasp box's angle; "
                                     f"detector {config.detector} predicts axis-aligned boxes "
                                     "(train one on `detector export --obb`)")
        return source

    def _pick_box_source(self, policy: Policy, config: RunConfig,
                         detector: GraspDetector | None) -> str:
        if not policy.config.use_grasp_box:
            return "none"
        if config.box != "auto":
            if config.box == "detector" and detector is None and self.live is None:
                raise PolicyRunError("box source 'detector' needs detector weights (here or "
                                     "the app's --detector)")
            if config.box == "prompt" and self.session.prompt is None:
                raise PolicyRunError("box source 'prompt': draw a prompt box on the front "
                                     "feed first")
            return config.box
        return resolve(True, self.session.prompt is not None,
                       detector is not None or self.live is not None,
                       ground_truth=self.robot.kind == "sim")

    def _observation(self, policy: Policy, snapshot: Observation,
                     detector: GraspDetector | None) -> PolicyObservation:
        twin = self.robot.twin
        names: tuple[str, ...] = tuple(twin.task.class_names)
        source = self.box_source
        angle = policy.config.box_angle
        box: np.ndarray | None
        obb: np.ndarray | None = None  # the oriented box, for a policy that reads the angle
        if source == "detector" and detector is not None:
            from robograsp.detection.detector import box_classes  # as labelling does

            classes = box_classes(twin.task.prompted, twin.target, names, detector.names)
            front = snapshot.images[FRONT_CAMERA]
            if angle:
                boxes, obbs = detector.detect_oriented([front], classes)
                box, obb = boxes[0], obbs[0]
            else:
                box = detector.detect([front], classes)[0]
            names = detector.names
        elif source == "detector" and self.live is not None:
            box, live_obb = self.live.best_boxes()
            obb = live_obb if angle else None
        elif source == "prompt":
            prompt = self.session.prompt
            box = np.asarray(prompt.grasp_box() if prompt is not None else NO_BOX)
        elif source == "gt":
            box = np.asarray(snapshot.grasp_box, dtype=np.float64)
            obb = np.asarray(snapshot.grasp_obb, dtype=np.float64) if angle else None
        else:
            box = None
        self.box = np.asarray(NO_BOX if box is None else box, dtype=np.float64)
        self.box_names = names
        self.obb = obb
        missing = [c for c in policy.config.cameras if c not in snapshot.images]
        if missing:
            raise PolicyRunError(f"policy {policy.path} needs cameras {missing} the rig "
                                 f"does not have ({', '.join(snapshot.images)})")
        images = {c: snapshot.images[c] for c in policy.config.cameras}
        from robograsp.policies.policy import PolicyObservation  # loaded by _run already

        return PolicyObservation(images, np.asarray(snapshot.ee_pose), float(snapshot.gripper),
                                 box, names, obb)

    # --- status -------------------------------------------------------------------------
    def intent(self) -> np.ndarray | None:
        """What the policy is about to do, while it drives: the chunk it executes (rows of
        tool x, y, z and the gripper command, after the gripper rule, whatever the
        action layout) then the rest of the predicted horizon; None while the operator has
        the arm or nothing runs."""
        horizon, chunk, policy = self.horizon, self.chunk, self.policy
        if self.state != "policy" or horizon is None or chunk is None or policy is None:
            return None
        rest = horizon[policy.config.n_obs_steps - 1 + len(chunk):]
        rows = np.concatenate([chunk, rest]) if len(rest) else chunk
        columns = [policy.action_layout.index(c) for c in ("x", "y", "z", "gripper")]
        return rows[:, columns]

    def _plan_status(self) -> dict[str, Any] | None:
        plan = self.intent()
        if plan is None:
            return None
        closing = np.flatnonzero(plan[:, 3] > 0.5)
        return {"steps": int(len(plan)), "closes_in": int(closing[0]) if len(closing) else None,
                "end": [round(float(v), 4) for v in plan[-1, :3]]}

    def status(self) -> dict[str, Any]:
        cfg = self._config
        return {
            "plan": self._plan_status(),
            "state": self.state,
            "checkpoint": str(cfg.checkpoint) if cfg is not None else None,
            "policy": self.policy.kind if self.policy is not None else None,
            "box_source": self.box_source,
            "box_guidance": cfg.box_guidance if cfg is not None else None,
            "recording": bool(cfg.record) if cfg is not None else False,
            "steps": self.steps,
            "policy_steps": self.policy_steps,
            "takeovers": self.takeovers,
            "infer_ms": round(self.infer_ms, 1),
            "error": self.error,
            "saved": str(self.saved) if self.saved is not None else None,
        }
