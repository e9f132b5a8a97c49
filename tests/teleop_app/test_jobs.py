"""Background jobs: real `robograsp` subprocesses launched over the app's HTTP API.

A quick training run on recorded twin episodes reaches progress 1 and reports its
checkpoint; a cancelled job's process group is gone; off-list commands get 400; without
the token the API answers 401.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
import urllib.error
import urllib.request
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

from robograsp.collect import CollectConfig, collect
from teleop_app.app import TeleopApp
from teleop_app.jobs.commands import CommandNotAllowedError, prepare
from teleop_app.jobs.confine import DataRoots
from teleop_app.jobs.manager import JobManager, _kill_group, group_alive
from tests.teleop_app.conftest import start_app

TOKEN = "lab-token-0123456789"


@pytest.fixture(scope="module")
def episodes(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("job_episodes")
    collect(CollectConfig(task="pick_big", episodes=2, out=out, seed=3), progress=False)
    return out


def call(app: TeleopApp, method: str, path: str, body: Any = None,
         token: str | None = None) -> tuple[int, Any]:
    url = f"http://127.0.0.1:{app.cfg.xr_port}{path}"
    data = None if body is None else (body if isinstance(body, bytes)
                                      else json.dumps(body).encode())
    req = urllib.request.Request(url, data=data, method=method)
    # As the app's own page sends them: JSON bodies from the app's own origin (the server
    # refuses cross-site and non-JSON actions, teleop_app/server/xr_server.py).
    req.add_header("Origin", f"http://127.0.0.1:{app.cfg.xr_port}")
    if data is not None:
        req.add_header("Content-Type", "application/json")
    if token:
        req.add_header("Authorization", f"Bearer {token}")
    try:
        with urllib.request.urlopen(req, timeout=30) as r:
            return r.status, json.load(r)
    except urllib.error.HTTPError as exc:
        return exc.code, json.load(exc)


def wait_job(app: TeleopApp, job_id: str, until: Callable[[dict[str, Any]], bool],
             timeout: float, what: str) -> dict[str, Any]:
    deadline = time.monotonic() + timeout
    while True:
        status, job = call(app, "GET", f"/api/jobs/{job_id}")
        assert status == 200, job
        if until(job):
            return job
        if time.monotonic() > deadline:
            pytest.fail(f"timed out after {timeout} s waiting for {what}: {job}")
        time.sleep(0.2)


def train_args(data: Path, *extra: str) -> list[str]:
    return ["train", "--policy", "dp", "--data", str(data), "--threads", "1", *extra]


# --- the command allow-list ---------------------------------------------------------------
def test_only_allowed_commands_parse(tmp_path: Path, episodes: Path) -> None:
    roots = DataRoots(tmp_path / "jobs", recordings=tmp_path, extra=(episodes,))
    for bad in (["collect", "--task", "pick_big"], ["detector", "export", "x", "--out", "y"],
                [], ["dataset", "check", "."]):
        with pytest.raises(CommandNotAllowedError, match="not allowed"):
            prepare(bad, tmp_path / "job", tmp_path, roots)
    with pytest.raises(CommandNotAllowedError, match="--data"):
        prepare(["train", "--policy", "dp"], tmp_path / "job", tmp_path, roots)
    with pytest.raises(CommandNotAllowedError, match="list of strings"):
        prepare("train --policy dp", tmp_path / "job", tmp_path, roots)
    with pytest.raises(CommandNotAllowedError, match="help"):
        prepare(["train", "--help"], tmp_path / "job", tmp_path, roots)
    cmd = prepare(train_args(episodes, "--preset", "quick"), tmp_path / "job", tmp_path,
                  roots)
    assert cmd.kind == "train" and cmd.argv[-3:] == ("--out", str(tmp_path / "job" / "run"),
                                                     "--json")
    assert cmd.outputs["checkpoint"] == str(tmp_path / "job" / "run" / "checkpoints" / "last.pt")
    cmd = prepare(["eval", "--checkpoint", "r", "--task", "pick_big"], tmp_path / "j", tmp_path,
                  roots)
    assert cmd.kind == "eval" and cmd.outputs["report"] == str(tmp_path / "j" / "eval.json")
    cmd = prepare(["detector", "train", "--data", "d.yaml"], tmp_path / "j", tmp_path, roots)
    assert cmd.kind == "detector train" and cmd.total == 25


# --- the HTTP API with real subprocesses --------------------------------------------------
def test_quick_training_job_runs_to_done(tmp_path: Path, episodes: Path) -> None:
    app = start_app(tmp_path, data_roots=(episodes,))  # the episodes live outside rec/
    try:
        status, body = call(app, "POST", "/api/jobs",
                            {"command": train_args(episodes, "--preset", "quick",
                                                   "--steps", "20")})
        assert status == 201, body
        job_id = body["id"]
        seen: list[float] = []
        def finished(j: dict[str, Any]) -> bool:
            seen.append(j["progress"])
            return j["state"] in ("done", "failed", "cancelled")

        job = wait_job(app, job_id, finished, timeout=240,
                       what="the quick training job to finish")
        assert job["state"] == "done", job["log_tail"]
        assert job["progress"] == 1.0 and job["exit_code"] == 0
        assert seen == sorted(seen), f"progress went backwards: {seen}"
        ckpt = Path(job["outputs"]["checkpoint"])
        assert ckpt.is_file()
        assert ckpt.parent.parent == app.cfg.jobs_folder.resolve() / job_id / "run"
        assert job["result"]["checkpoint"] == str(ckpt) and job["result"]["steps"] == 20
        status, listing = call(app, "GET", "/api/jobs")
        assert status == 200 and [j["id"] for j in listing["jobs"]] == [job_id]
        status, metrics = call(app, "GET", f"/api/jobs/{job_id}/metrics")
        assert status == 200 and metrics["step"][-1] == 20 and len(metrics["loss"]) == 4
    finally:
        app.stop()
    # Finished jobs are listed again by the next app session (jobs.json per job folder).
    again = JobManager(app.cfg.jobs_folder)
    assert [j.id for j in again.list()] == [job_id] and again.get(job_id).state == "done"


@pytest.fixture
def app_with_episodes(tmp_path: Path, episodes: Path) -> Iterator[TeleopApp]:
    running = start_app(tmp_path, data_roots=(episodes,))
    yield running
    running.stop()


def test_cancel_running_and_queued_jobs(app_with_episodes: TeleopApp, episodes: Path) -> None:
    app = app_with_episodes
    long = train_args(episodes, "--preset", "quick", "--steps", "100000")
    status, a = call(app, "POST", "/api/jobs", {"command": long})
    assert status == 201
    status, b = call(app, "POST", "/api/jobs", {"command": long})
    assert status == 201
    job_a = wait_job(app, a["id"], lambda j: j["state"] == "running" and j["progress"] > 0,
                     timeout=120, what="job A to run and log a step")
    job_b = call(app, "GET", f"/api/jobs/{b['id']}")[1]
    assert job_b["state"] == "queued" and job_b["pid"] is None  # one job at a time
    status, job_b = call(app, "DELETE", f"/api/jobs/{b['id']}")
    assert status == 200 and job_b["state"] == "cancelled"
    pid = job_a["pid"]
    assert group_alive(pid)
    status, job_a = call(app, "DELETE", f"/api/jobs/{a['id']}")
    assert status == 200 and job_a["state"] == "cancelled", job_a
    assert not group_alive(pid)  # the process and anything it started
    with pytest.raises(ProcessLookupError):
        os.kill(pid, 0)
    assert call(app, "GET", f"/api/jobs/{b['id']}")[1]["state"] == "cancelled"  # never ran


def test_failed_job_reports_and_app_stays_up(app: TeleopApp, tmp_path: Path) -> None:
    status, body = call(app, "POST", "/api/jobs",
                        {"command": train_args(app.cfg.out / "nothing-here", "--preset",
                                               "quick")})
    assert status == 201
    job = wait_job(app, body["id"], lambda j: j["state"] in ("done", "failed"), timeout=120,
                   what="the job to fail")
    assert job["state"] == "failed" and job["exit_code"] == 2
    assert "nothing-here" in job["error"], job
    assert call(app, "GET", "/api/status")[0] == 200


def test_bad_requests(app: TeleopApp) -> None:
    status, body = call(app, "POST", "/api/jobs", {"command": ["collect", "--task", "pick_big"]})
    assert status == 400 and "'collect'" in body["error"] and "detector train" in body["error"]
    status, body = call(app, "POST", "/api/jobs", b"not json")
    assert status == 400 and "JSON" in body["error"]
    status, body = call(app, "POST", "/api/jobs", {"cmd": ["train"]})
    assert status == 400
    assert call(app, "GET", "/api/jobs/nope")[0] == 404
    assert call(app, "DELETE", "/api/jobs/nope")[0] == 404
    assert call(app, "GET", "/api/jobs")[1] == {"jobs": []}


def test_jobs_api_needs_the_token(tmp_path: Path) -> None:
    app = start_app(tmp_path, token=TOKEN)
    try:
        assert call(app, "GET", "/api/jobs")[0] == 401
        status, _ = call(app, "POST", "/api/jobs", {"command": ["eval", "--checkpoint", "x",
                                                                "--task", "pick_big"]})
        assert status == 401 and app.jobs.list() == []
        assert call(app, "DELETE", "/api/jobs/x")[0] == 401
        assert call(app, "GET", "/api/jobs", token=TOKEN)[0] == 200
        assert call(app, "GET", "/api/jobs", token="wrong-token-000000")[0] == 401
    finally:
        app.stop()


def test_cancel_ends_the_whole_process_group() -> None:
    """What DELETE relies on: the leader and a child it started are both gone."""
    script = ("import subprocess, sys, time; subprocess.Popen([sys.executable, '-c', "
              "'import time; time.sleep(60)']); print('up', flush=True); time.sleep(60)")
    proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE,
                            start_new_session=True)
    assert proc.stdout is not None and proc.stdout.readline().strip() == b"up"
    children = subprocess.run(["pgrep", "-g", str(proc.pid)], capture_output=True, text=True,
                              check=False).stdout.split()
    assert len(children) == 2, children
    _kill_group(proc)
    assert not group_alive(proc.pid)
