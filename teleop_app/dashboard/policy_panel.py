"""The dashboard's Policy run panel: pick a checkpoint and a grasp-box source, Run / Stop /
Resume, and the live view of the run (predicted action chunk in 3D, box on the front feed).

Everything goes through the PolicyRunner (teleop_app/policy_run/runner.py); a GUI
callback only starts, stops or resumes a run and never waits on the policy (loading and
inference happen on the runner's thread; Stop waits at most one policy period plus the
episode's save). The panel refreshes on its own timer thread at REFRESH_HZ.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

import cv2
import numpy as np
import viser

from robograsp.errors import RoboGraspError
from robograsp.tasks.grasp_box import obb_corners
from teleop_app.policy_run.checkpoints import finished_runs
from teleop_app.policy_run.runner import BOX_SOURCES, MAX_BOX_GUIDANCE, PolicyRunner, RunConfig
from teleop_app.timing import FixedRate

if TYPE_CHECKING:
    from teleop_app.jobs.manager import JobManager

REFRESH_HZ = 5.0
TYPED = "(path below)"
HORIZON_COLOUR = (255, 120, 0)  # the predicted horizon (spline)
CHUNK_COLOUR = (0, 200, 255)  # the executed chunk (points)
BOX_COLOUR = (60, 255, 60)  # the grasp box the policy sees (front feed, RGB; green)
Gate = Callable[[Callable[[], object]], Callable[[object], None]]


def draw_policy_box(image: np.ndarray, box: np.ndarray, label: str,
                    obb: np.ndarray | None = None) -> np.ndarray:
    """A copy of `image` with the normalised grasp box (6,) drawn in BOX_COLOUR (nothing
    when its confidence is 0); with `obb` (7,) present, the rotated box instead, as the
    policy reading the box's angle sees it."""
    _, cx, cy, bw, bh, conf = (float(v) for v in box)
    if conf <= 0:
        return image
    out = np.ascontiguousarray(image).copy()
    h, w = out.shape[:2]
    p0 = (int((cx - bw / 2) * w), int((cy - bh / 2) * h))
    p1 = (int((cx + bw / 2) * w), int((cy + bh / 2) * h))
    if obb is not None and float(obb[6]) > 0:
        corners = np.round(obb_corners(np.asarray(obb, np.float64), w, h)).astype(np.int32)
        cv2.polylines(out, [corners], True, BOX_COLOUR, 2)
        p0 = (int(corners[:, 0].min()), int(corners[:, 1].min()))
    else:
        cv2.rectangle(out, p0, p1, BOX_COLOUR, 2)
    cv2.putText(out, label, (p0[0], max(10, p0[1] - 4)), cv2.FONT_HERSHEY_SIMPLEX, 0.4,
                BOX_COLOUR, 1, cv2.LINE_AA)
    return out


class PolicyPanel:
    def __init__(self, server: viser.ViserServer, runner: PolicyRunner, jobs: JobManager,
                 recordings: Path, notify: Callable[[str], None],
                 gated: Gate | None = None) -> None:
        """jobs and recordings: where the Checkpoint list finds finished training runs (the
        jobs' outputs, and runs/ beside the recordings folder); notify: the operator's
        status line; gated: wraps the callbacks that move the arm (Run, Resume) so that
        only the operator's clicks act (control_panel.py); Stop is open to every client."""
        self.server, self.runner, self.jobs, self.notify = server, runner, jobs, notify
        self._gated: Gate = gated if gated is not None else (lambda f: lambda _: f())
        self._extra_dirs = (Path(recordings).parent / "runs",)
        self._spline: object | None = None
        self._points: object | None = None
        self._shown: int | None = None  # id() of the horizon drawn
        self._build()
        self._running = threading.Event()
        self._running.set()
        self._thread = threading.Thread(target=self._run, name="policy-panel", daemon=True)
        self._thread.start()

    def _build(self) -> None:
        gui = self.server.gui
        with gui.add_folder("Policy run", expand_by_default=False):
            self.checkpoint = gui.add_dropdown("Checkpoint", self._choices(),
                                               initial_value=self._choices()[0])
            self.path = gui.add_text("Path", initial_value="",
                                     hint="a run folder or .pt (used when typed)")
            self.refresh_btn = gui.add_button("Refresh runs", icon="refresh")
            self.box = gui.add_dropdown("Grasp box", BOX_SOURCES, initial_value="auto",
                                        hint="auto: prompt box, else detector, else twin")
            self.detector = gui.add_text("Detector", initial_value="",
                                         hint="optional weights .pt for this run")
            self.guidance = gui.add_number(
                "Box guidance", initial_value=1.0, min=0.0, max=MAX_BOX_GUIDANCE, step=0.5,
                hint="RoboGrasp: 1 samples as trained; 2 leans harder on the box "
                     "(a batch of two per plan; docs/policies.md)")
            self.record = gui.add_checkbox("Record episode", initial_value=True)
            self.run_btn = gui.add_button("Run policy", icon="player-play", color="green")
            self.stop_btn = gui.add_button("Stop policy", icon="player-stop", color="red",
                                           disabled=True)
            self.resume_btn = gui.add_button("Resume policy", icon="player-track-next",
                                             disabled=True)
            self.state_md = gui.add_markdown("idle")
        self.refresh_btn.on_click(lambda _: self.refresh())
        self.run_btn.on_click(self._gated(self.run))
        self.stop_btn.on_click(lambda _: self.stop_run())
        self.resume_btn.on_click(self._gated(lambda: self._guard(self.runner.resume)))

    def _choices(self) -> list[str]:
        runs = [str(p) for p in finished_runs(self.jobs, self._extra_dirs)]
        return runs + [TYPED] if runs else [TYPED]

    def refresh(self) -> None:
        choices = self._choices()
        if list(self.checkpoint.options) != choices:
            keep = self.checkpoint.value if self.checkpoint.value in choices else choices[0]
            self.checkpoint.options = choices
            self.checkpoint.value = keep

    def _guard(self, action: Callable[[], object]) -> None:
        try:
            action()
        except RoboGraspError as exc:
            self.notify(f"error: {exc}")

    def config(self) -> RunConfig:
        """The run the form describes (ConfigError / CheckpointError naming the field)."""
        chosen = self.path.value.strip() or (
            "" if self.checkpoint.value == TYPED else self.checkpoint.value)
        if not chosen:
            raise RoboGraspError("pick a checkpoint, or type a run folder / .pt path")
        weights = self.detector.value.strip()
        return RunConfig(Path(chosen), box=self.box.value,
                         detector=Path(weights) if weights else None,
                         record=bool(self.record.value),
                         box_guidance=float(self.guidance.value))

    def run(self) -> None:
        self._guard(lambda: self.runner.start(self.config()))

    def stop_run(self) -> None:
        self._guard(self.runner.stop)

    # --- live view ----------------------------------------------------------------------
    def overlay(self, image: np.ndarray) -> np.ndarray:
        """The front feed with the box the running policy sees."""
        runner = self.runner
        if not runner.active or runner.box_source == "none":
            return image
        return draw_policy_box(image, runner.box, f"policy box ({runner.box_source})",
                               runner.obb)

    def _update_scene(self) -> None:
        runner = self.runner
        horizon, chunk = runner.horizon, runner.chunk
        if not runner.active or horizon is None or chunk is None:
            self._clear_scene()
            return
        if self._shown == id(horizon):
            return
        self._shown = id(horizon)
        scene = self.server.scene
        pts = np.asarray(horizon[:, :3], dtype=np.float32)
        self._spline = scene.add_spline_catmull_rom(
            "/policy/horizon", pts, thickness=0.006, color=HORIZON_COLOUR)
        self._points = scene.add_point_cloud(
            "/policy/chunk", np.asarray(chunk[:, :3], dtype=np.float32),
            colors=CHUNK_COLOUR, point_size=0.012)

    def _clear_scene(self) -> None:
        for handle in (self._spline, self._points):
            if handle is not None:
                handle.remove()  # type: ignore[attr-defined]
        self._spline = self._points = None
        self._shown = None

    @property
    def showing_chunk(self) -> bool:
        return self._spline is not None

    def _update_state(self) -> None:
        s = self.runner.status()
        state = s["state"]
        self.run_btn.disabled = state in ("loading", "policy", "operator")
        self.stop_btn.disabled = state not in ("loading", "policy", "operator")
        self.resume_btn.disabled = state != "operator"
        lines = [f"**{state.upper()}**"
                 + (" · operator in control: release, then Resume" if state == "operator"
                    else "")]
        if s["policy"] is not None:
            guided = f" (guidance {s['box_guidance']:g})" if s["box_guidance"] != 1.0 else ""
            lines.append(f"`{s['policy']}` · box `{s['box_source']}`{guided} · "
                         f"{s['policy_steps']}/"
                         f"{s['steps']} steps by the policy · {s['takeovers']} take-overs · "
                         f"inference {s['infer_ms']:.0f} ms")
        if s["error"]:
            lines.append(s["error"])
        if s["saved"]:
            lines.append(f"saved `{Path(s['saved']).name}`")
        content = "  \n".join(lines)
        if self.state_md.content != content:
            self.state_md.content = content

    def _run(self) -> None:
        rate = FixedRate(REFRESH_HZ)
        i = 0
        while self._running.is_set():
            try:
                self._update_scene()
                self._update_state()
                if i % int(5 * REFRESH_HZ) == 0:
                    self.refresh()
            except Exception as exc:  # noqa: BLE001 - a display glitch must not kill the UI
                self.notify(f"policy panel: {exc}")
            i += 1
            rate.sleep()

    def stop(self) -> None:
        self._running.clear()
        self._thread.join(timeout=2.0)
