"""The job manager: a queue of `robograsp` subprocesses, their state, progress and results.

    submit(["train", ...]) ─► queued ─► running (own process group) ─► done / failed
                                └───────── cancel() ─────────► cancelled

One scheduler thread starts queued jobs while fewer than `max_running` run (1 by default:
training and detector jobs each want the whole GPU / all cores), reaps finished ones and
refreshes progress twice a second. Each job lives in `<jobs_dir>/<id>/`: `job.json` (its
state, its process group and the leader's start time, rewritten on every change),
`log.txt` (stdout + stderr) and the outputs of commands that would otherwise write to a
default folder. A job's crash only ends its own process: the app reads its exit code and log.

Bounds: a job only touches the data roots (commands.prepare), and at most `max_pending`
jobs are queued or running at once (QueueFullError past that: HTTP 429).

Jobs of an earlier app session are listed again on start. One that was still running when
that app died is stopped, never adopted: its process group, if still alive and still the
job's (same leader start time, same boot), gets SIGTERM then SIGKILL, and the job is
marked failed ("app stopped; job stopped on restart"). Adopting it would mean following a
process that is not our child (no exit code, no reliable end), for output nobody watched.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
import time
import uuid
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from teleop_app.jobs import progress as prog
from teleop_app.jobs.commands import JobCommand, JobError, UnknownJobError, prepare
from teleop_app.jobs.confine import DataRoots
from teleop_app.jobs.errors import QueueFullError
from teleop_app.jobs.procs import (
    TERM_GRACE_S,
    boot_id,
    group_alive,
    kill_group,
    proc_info,
    stop_orphan,
)

__all__ = ["FINISHED", "STATES", "TERM_GRACE_S", "Job", "JobManager", "group_alive"]

STATES = ("queued", "running", "done", "failed", "cancelled")
FINISHED = ("done", "failed", "cancelled")
POLL_S = 0.5
MAX_PENDING = 16  # jobs queued + running at once; POST /api/jobs answers 429 past it
STOPPED_ON_RESTART = "app stopped; job stopped on restart"
JOB_FILE = "job.json"
LOG_FILE = "log.txt"


@dataclass
class Job:
    """One job's state, as served by GET /api/jobs (times are Unix seconds)."""

    id: str
    command: list[str]
    kind: str
    state: str = "queued"
    progress: float = 0.0
    pid: int | None = None
    created: float = field(default_factory=time.time)
    started: float | None = None
    finished: float | None = None
    exit_code: int | None = None
    log: str = ""
    outputs: dict[str, Any] = field(default_factory=dict)
    result: dict[str, Any] | None = None
    error: str | None = None
    total: int | None = None
    tasks: list[str] = field(default_factory=list)
    # The running job's process group (= its pid) and the leader's start time in clock
    # ticks after boot `boot_id`: enough to find it again, and never a reused pid, after
    # the app died. owner: [pid, start] of the app process that runs it.
    pgid: int | None = None
    proc_start: int | None = None
    boot_id: str | None = None
    owner: list[int] | None = None

    def to_json(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> Job:
        names = set(cls.__dataclass_fields__)
        return cls(**{k: v for k, v in data.items() if k in names})


class JobManager:
    """Runs allow-listed `robograsp` commands as subprocesses; thread-safe."""

    def __init__(self, jobs_dir: Path, max_running: int = 1, cwd: Path | None = None,
                 python: str = sys.executable, env: dict[str, str] | None = None, *,
                 recordings: Path | None = None, data_roots: tuple[Path, ...] = (),
                 max_pending: int = MAX_PENDING) -> None:
        """jobs_dir: where each job's folder goes; max_running: jobs run at once (the rest
        queue); cwd: where commands run (relative paths in them are relative to it);
        recordings, data_roots: with jobs_dir, the only folders a job may read or write;
        max_pending: jobs queued + running at most (submit raises QueueFullError past it).
        Jobs a dead app left running are stopped here (see the module docstring)."""
        if max_running < 1:
            raise JobError(f"--max-jobs must be >= 1, got {max_running}")
        if max_pending < max_running:
            raise JobError(f"max_pending ({max_pending}) must be >= --max-jobs "
                           f"({max_running})")
        self.jobs_dir = Path(jobs_dir).resolve()
        self.roots = DataRoots(self.jobs_dir, recordings, tuple(data_roots))
        self.max_running = max_running
        self.max_pending = max_pending
        self.cwd = Path(cwd or Path.cwd()).resolve()
        self.python = python
        self.env = {**os.environ, "PYTHONUNBUFFERED": "1", **(env or {})}
        self._jobs: dict[str, Job] = {}
        self._procs: dict[str, subprocess.Popen[bytes]] = {}
        self._commands: dict[str, JobCommand] = {}
        self._lock = threading.RLock()
        self._wake = threading.Event()
        self._running = threading.Event()
        self._thread: threading.Thread | None = None
        self._load()

    # --- public API ---------------------------------------------------------------------
    def submit(self, command: object) -> Job:
        """Queue a job; CommandNotAllowedError / JobPathError name the argument at fault,
        QueueFullError says the queue is full (all JobErrors)."""
        job_id = time.strftime("%Y%m%d-%H%M%S-") + uuid.uuid4().hex[:6]
        job_dir = self.jobs_dir / job_id
        cmd = prepare(command, job_dir, self.cwd, self.roots)
        job = Job(id=job_id, command=list(cmd.argv), kind=cmd.kind,
                  log=str(job_dir / LOG_FILE), outputs=dict(cmd.outputs), total=cmd.total,
                  tasks=list(cmd.tasks))
        with self._lock:  # count and insert under one lock: concurrent POSTs cannot overshoot
            pending = sum(1 for j in self._jobs.values() if j.state in ("queued", "running"))
            if pending >= self.max_pending:
                raise QueueFullError(f"{pending} jobs are queued or running, the most this "
                                     f"app takes ({self.max_pending}); wait for one to "
                                     "finish or cancel one")
            job_dir.mkdir(parents=True, exist_ok=True)
            self._jobs[job_id] = job
            self._commands[job_id] = cmd
            self._save(job)
        self._wake.set()
        return job

    def get(self, job_id: str) -> Job:
        with self._lock:
            job = self._jobs.get(job_id)
            if job is None:
                raise UnknownJobError(f"no job {job_id!r}")
            return Job.from_json(job.to_json())  # a copy: callers never see it change

    def list(self) -> list[Job]:
        """All jobs, newest first."""
        with self._lock:
            jobs = [Job.from_json(j.to_json()) for j in self._jobs.values()]
        return sorted(jobs, key=lambda j: j.created, reverse=True)

    def cancel(self, job_id: str) -> Job:
        """Cancel a queued job, or end a running one and its children (the process group:
        SIGTERM, then SIGKILL after TERM_GRACE_S). A finished job is returned as is."""
        with self._lock:
            job = self._jobs.get(job_id)
            if job is None:
                raise UnknownJobError(f"no job {job_id!r}")
            proc = self._procs.get(job_id)
            if job.state == "queued":
                self._finish(job, "cancelled", None)
            elif job.state == "running":
                job.error = "cancelled"
        if proc is not None and proc.poll() is None:
            kill_group(proc)
            with self._lock:
                self._reap(job_id, cancelled=True)
        return self.get(job_id)

    def log_tail(self, job_id: str, lines: int = 40) -> list[str]:
        return prog.tail_lines(Path(self.get(job_id).log), lines)

    def loss_curve(self, job_id: str) -> tuple[list[float], list[float]]:
        metrics = self.get(job_id).outputs.get("metrics")
        if not metrics or not str(metrics).endswith(".jsonl"):
            return [], []
        return prog.loss_curve(Path(metrics))

    # --- lifecycle ----------------------------------------------------------------------
    def start(self) -> None:
        if self._thread is not None:
            return
        self._running.set()
        self._thread = threading.Thread(target=self._run, name="jobs", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """Stop the scheduler and end every running job (nothing outlives the app)."""
        self._running.clear()
        self._wake.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        with self._lock:
            ids = [i for i, j in self._jobs.items() if j.state in ("running", "queued")]
        for job_id in ids:
            with self._lock:
                self._jobs[job_id].error = "app stopped"
            self.cancel(job_id)

    # --- scheduler ----------------------------------------------------------------------
    def _run(self) -> None:
        while self._running.is_set():
            try:
                self.poll()
            except Exception as exc:  # noqa: BLE001 - the scheduler must survive anything
                print(f"jobs: {exc}", file=sys.stderr)
            self._wake.wait(POLL_S)
            self._wake.clear()

    def poll(self) -> None:
        """Reap finished processes, refresh progress, start queued jobs (one pass)."""
        with self._lock:
            for job_id, proc in list(self._procs.items()):
                if proc.poll() is not None:
                    self._reap(job_id)
                else:
                    self._refresh(self._jobs[job_id])
            running = sum(1 for j in self._jobs.values() if j.state == "running")
            queued = sorted((j for j in self._jobs.values() if j.state == "queued"),
                            key=lambda j: j.created)
            for job in queued[:max(0, self.max_running - running)]:
                self._launch(job)

    def _launch(self, job: Job) -> None:
        cmd = self._commands.get(job.id)
        argv = list(cmd.argv) if cmd else job.command
        try:
            with open(job.log, "ab") as log:
                proc = subprocess.Popen(
                    [self.python, "-m", "robograsp.cli", *argv], cwd=self.cwd, env=self.env,
                    stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT,
                    start_new_session=True)  # own process group: cancel ends its children
        except OSError as exc:
            job.error = f"could not start: {exc}"
            self._finish(job, "failed", None)
            return
        self._procs[job.id] = proc
        job.state, job.pid, job.started = "running", proc.pid, time.time()
        info, me = proc_info(proc.pid), proc_info(os.getpid())
        job.pgid, job.boot_id = proc.pid, boot_id()  # own session: group id = its pid
        job.proc_start = info.start if info is not None else None
        job.owner = [me.pid, me.start] if me is not None else None
        self._save(job)

    def _refresh(self, job: Job) -> None:
        value = self._progress(job)
        if value is not None and abs(value - job.progress) > 1e-6:
            job.progress = round(value, 4)
            self._save(job)

    def _progress(self, job: Job) -> float | None:
        out = job.outputs
        if job.kind == "train":
            return prog.train_progress(Path(out["run_dir"]), job.total)
        if job.kind == "detector train":
            return prog.detector_progress(Path(out["run_dir"]), job.total)
        if job.kind == "reproduce":
            return prog.reproduce_progress(Path(out["run_dir"]), job.tasks)
        return prog.log_progress(Path(job.log))

    def _reap(self, job_id: str, cancelled: bool = False) -> None:
        proc = self._procs.pop(job_id, None)
        job = self._jobs[job_id]
        if proc is None or job.state in FINISHED:
            return
        code = proc.wait()
        job.result = prog.last_json_line(Path(job.log))
        if cancelled or job.error in ("cancelled", "app stopped"):
            self._finish(job, "cancelled", code)
        elif code == 0:
            job.progress = 1.0
            self._finish(job, "done", code)
        else:
            lines = prog.tail_lines(Path(job.log), 1)
            job.error = f"exit code {code}" + (f": {lines[-1]}" if lines else "")
            self._finish(job, "failed", code)

    def _finish(self, job: Job, state: str, code: int | None) -> None:
        job.state, job.exit_code, job.finished = state, code, time.time()
        if state != "done":
            job.error = job.error or state
        self._commands.pop(job.id, None)
        self._save(job)

    # --- persistence --------------------------------------------------------------------
    def _save(self, job: Job) -> None:
        path = self.jobs_dir / job.id / JOB_FILE
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = path.with_suffix(".tmp")
            tmp.write_text(json.dumps(job.to_json(), indent=1))
            os.replace(tmp, path)
        except OSError as exc:  # a full disk must not stop the job or the app
            job.error = job.error or f"could not save {path}: {exc}"

    def _load(self) -> None:
        if not self.jobs_dir.is_dir():
            return
        for path in self.jobs_dir.glob(f"*/{JOB_FILE}"):
            try:
                job = Job.from_json(json.loads(path.read_text()))
            except (OSError, ValueError, TypeError):
                continue
            if job.state not in FINISHED:
                if _owner_alive(job):
                    continue  # another live app on this jobs folder runs it: not ours
                job.error = self._end_orphan(job)
                job.state, job.finished = "failed", job.finished or time.time()
                self._save(job)
            self._jobs[job.id] = job

    @staticmethod
    def _end_orphan(job: Job) -> str:
        """Stop what a dead app left of `job`; the reason the job is marked failed."""
        if job.state != "running" or job.pgid is None:
            return "app stopped while the job was " + job.state
        outcome = stop_orphan(job.pgid, job.proc_start, job.boot_id)
        if outcome == "stopped":
            return STOPPED_ON_RESTART
        if outcome == "foreign":
            return (f"app stopped while the job was running (process group {job.pgid} now "
                    "belongs to another program, left alone)")
        return "app stopped while the job was running"


def _owner_alive(job: Job) -> bool:
    """Whether the app process that ran `job` is still alive (the same process: same pid,
    same start time, same boot), i.e. another app shares this jobs folder."""
    if not job.owner or job.boot_id != boot_id():
        return False
    pid, start = job.owner
    info = proc_info(pid)
    return info is not None and info.start == start


# Kept for callers (tests) that end a Popen'd group themselves.
_kill_group = kill_group
