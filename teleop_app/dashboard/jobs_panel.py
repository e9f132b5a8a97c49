"""The dashboard's Jobs panel: launch `robograsp` jobs, watch them, cancel them, read results.

Everything goes through the app's JobManager (teleop_app/jobs/manager.py), the same one
the /api/jobs HTTP API drives, so a job started from a script shows here and survives a
browser reload. The panel refreshes on its own timer thread at REFRESH_HZ; a GUI callback
only queues or cancels a job and never waits for one.
"""

from __future__ import annotations

import shlex
import threading
import time
from pathlib import Path

import cv2
import numpy as np
import viser

from robograsp.errors import RoboGraspError
from robograsp.policies.config import PRESETS
from robograsp.policies.registry import policy_names
from robograsp.tasks.registry import TASKS
from teleop_app.jobs.manager import FINISHED, Job, JobManager
from teleop_app.timing import FixedRate

REFRESH_HZ = 2.0
JOB_TYPES = ("train", "detector train", "detector label", "eval", "reproduce")
NONE = "(none)"
LOG_LINES = 12
RUNS_LISTED = 10


def build_command(kind: str, *, policy: str, preset: str, data: str, task: str,
                  checkpoint: str, extra: str, out_dir: Path) -> list[str]:
    """The `robograsp` arguments of one panel launch. data: the recordings folder (train,
    label) or a YOLO data.yaml (detector train); checkpoint: a run folder / .pt (eval) or
    detector weights (label); extra: more options, shell-quoted."""
    if kind == "train":
        args = ["train", "--policy", policy, "--data", data, "--preset", preset]
    elif kind == "detector train":
        args = ["detector", "train", "--data", data]
    elif kind == "detector label":
        args = ["detector", "label", data, "--weights", checkpoint]
    elif kind == "eval":
        args = ["eval", "--checkpoint", checkpoint, "--task", task]
    elif kind == "reproduce":
        args = ["reproduce", "--preset", preset, "--out",
                str(out_dir / f"reproduce_{preset}_{time.strftime('%Y%m%dT%H%M%S')}")]
    else:
        raise RoboGraspError(f"unknown job type {kind!r}; valid: {', '.join(JOB_TYPES)}")
    try:
        return args + shlex.split(extra)
    except ValueError as exc:
        raise RoboGraspError(f"extra options: {exc}") from None


def summarize(job: Job) -> str:
    """One line of results: loss (train), mAP (detector), TSR / GSR (eval), or the error."""
    r = job.result or {}
    if job.state == "failed":
        return f"failed: {job.error}"
    if job.state != "done":
        return job.state
    if job.kind == "train" and "final_loss" in r:
        return f"loss {r['final_loss']:.4f} · {r.get('steps')} steps"
    if job.kind == "detector train" and "map50" in r:
        return f"mAP50 {r['map50']:.3f} · mAP50-95 {r['map50_95']:.3f}"
    if job.kind == "eval" and "tsr" in r:
        return f"TSR {100 * r['tsr']:.1f}% · GSR {100 * r['gsr']:.1f}%"
    if job.kind == "detector label" and "detected_fraction" in r:
        return f"{100 * r['detected_fraction']:.1f}% frames with a box"
    if job.kind == "reproduce":
        return f"[results.md]({job.outputs.get('results')})"
    return "done"


class JobsPanel:
    def __init__(self, server: viser.ViserServer, jobs: JobManager, data_dir: Path,
                 task: str) -> None:
        self.server, self.jobs = server, jobs
        self.launched: list[str] = []
        self._selected: str | None = None
        self._shown_log: list[str] = []
        self._charts_of: str | None = None
        self._lock = threading.RLock()
        self._build(data_dir, task)
        self._running = threading.Event()
        self._running.set()
        self._thread = threading.Thread(target=self._run, name="jobs-panel", daemon=True)
        self._thread.start()

    def _build(self, data_dir: Path, task: str) -> None:
        gui = self.server.gui
        with gui.add_folder("Jobs", expand_by_default=False):
            self.kind = gui.add_dropdown("Job", JOB_TYPES, initial_value="train")
            self.policy = gui.add_dropdown("Policy", policy_names(), initial_value="robograsp")
            self.preset = gui.add_dropdown("Preset", PRESETS, initial_value="quick")
            self.task = gui.add_dropdown("Task", list(TASKS), initial_value=task)
            self.data = gui.add_text("Data", initial_value=str(data_dir),
                                     hint="recordings folder (detector train: data.yaml)")
            self.checkpoint = gui.add_text("Checkpoint", initial_value="",
                                           hint="eval: run folder or .pt; label: weights")
            self.extra = gui.add_text("Options", initial_value="",
                                      hint="more robograsp options, e.g. --steps 200")
            self.launch_btn = gui.add_button("Launch job", icon="player-play")
            self.message = gui.add_markdown("")
            self.selected = gui.add_dropdown("Selected job", [NONE], initial_value=NONE)
            self.state_md = gui.add_markdown("no jobs yet")
            self.progress = gui.add_progress_bar(0.0, animated=False)
            self.plot = gui.add_uplot(
                (np.zeros(2), np.zeros(2)), ({"label": "step"}, {"label": "loss",
                                                                "stroke": "#e8590c"}),
                title="training loss", aspect=2.0, visible=False)
            self.cancel_btn = gui.add_button("Cancel job", icon="square-x", color="red",
                                             disabled=True)
            self.log_md = gui.add_markdown("")
            self.runs_md = gui.add_markdown("")
            blank = np.full((8, 8, 3), 255, np.uint8)
            self.charts = [gui.add_image(blank, label=n, visible=False) for n in ("TSR", "GSR")]
        self.launch_btn.on_click(lambda _: self.launch())
        self.cancel_btn.on_click(lambda _: self.cancel())
        self.selected.on_update(lambda _: self._select(self.selected.value))

    # --- actions (GUI callbacks) --------------------------------------------------------
    def launch(self) -> Job | None:
        try:
            argv = build_command(self.kind.value, policy=self.policy.value,
                                 preset=self.preset.value, data=self.data.value,
                                 task=self.task.value, checkpoint=self.checkpoint.value,
                                 extra=self.extra.value, out_dir=self.jobs.jobs_dir)
            job = self.jobs.submit(argv)
        except RoboGraspError as exc:
            self.message.content = f"**error:** {exc}"
            return None
        self.launched.append(job.id)
        self.message.content = f"queued `{job.id}`: `robograsp {' '.join(job.command)}`"
        self._select(job.id)
        return job

    def cancel(self) -> None:
        if self._selected is not None:
            job_id = self._selected
            threading.Thread(target=self.jobs.cancel, args=(job_id,), daemon=True).start()
            self.message.content = f"cancelling `{job_id}`"

    def _select(self, job_id: str) -> None:
        with self._lock:
            self._selected = None if job_id == NONE else job_id
            self._shown_log = []
            self._charts_of = None
        self.refresh()

    # --- refresh (timer thread) ---------------------------------------------------------
    def _run(self) -> None:
        rate = FixedRate(REFRESH_HZ)
        while self._running.is_set():
            try:
                self.refresh()
            except Exception as exc:  # noqa: BLE001 - a display glitch must not kill the panel
                self.message.content = f"jobs panel: {exc}"
            rate.sleep()

    def refresh(self) -> None:
        with self._lock:
            self._refresh()

    def _refresh(self) -> None:
        jobs = self.jobs.list()
        ids = [j.id for j in jobs] or [NONE]
        if list(self.selected.options) != ids:
            self.selected.options = ids
        if self._selected is None and jobs:
            self._selected = jobs[0].id
        if self._selected is not None and self.selected.value != self._selected \
                and self._selected in ids:
            self.selected.value = self._selected
        job = next((j for j in jobs if j.id == self._selected), None)
        self._show_job(job)
        self._show_runs([j for j in jobs if j.state in FINISHED])

    def _show_job(self, job: Job | None) -> None:
        if job is None:
            self.cancel_btn.disabled = True
            return
        self.progress.value = round(100.0 * job.progress, 1)
        self.progress.animated = job.state == "running"
        self.cancel_btn.disabled = job.state in FINISHED
        took = ""
        if job.started:
            took = f" · {(job.finished or time.time()) - job.started:.0f} s"
        pid = f" · pid {job.pid}" if job.pid else ""
        self.state_md.content = (f"**{job.state}** {100 * job.progress:.0f}%{took}{pid}  \n"
                                 f"`robograsp {' '.join(job.command)}`  \n{summarize(job)}")
        steps, losses = self.jobs.loss_curve(job.id)
        self.plot.visible = len(steps) >= 2
        if len(steps) >= 2:
            self.plot.data = (np.asarray(steps, np.float64), np.asarray(losses, np.float64))
        log = self.jobs.log_tail(job.id, LOG_LINES)
        if log != self._shown_log:
            self._shown_log = log
            self.log_md.content = "```\n" + "\n".join(ln[-160:] for ln in log) + "\n```" \
                if log else ""
        self._show_charts(job)

    def _show_charts(self, job: Job) -> None:
        """A reproduce run's TSR / GSR charts, once they exist."""
        if self._charts_of == job.id:
            return
        charts = list(job.outputs.get("charts") or [])
        for i, handle in enumerate(self.charts):
            path = Path(charts[i]) if i < len(charts) else None
            image = cv2.imread(str(path)) if path is not None and path.is_file() else None
            handle.visible = image is not None
            if image is not None:
                handle.image = cv2.cvtColor(image, cv2.COLOR_BGR2RGB)
        if job.state in FINISHED:
            self._charts_of = job.id

    def _show_runs(self, finished: list[Job]) -> None:
        if not finished:
            self.runs_md.content = ""
            return
        rows = ["| job | type | result |", "|---|---|---|"]
        for j in finished[:RUNS_LISTED]:
            rows.append(f"| `{j.id}` | {j.kind} | {summarize(j)} |")
        content = "**Finished runs**\n\n" + "\n".join(rows)
        if self.runs_md.content != content:
            self.runs_md.content = content

    def stop(self) -> None:
        self._running.clear()
        self._thread.join(timeout=2.0)
