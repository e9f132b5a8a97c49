"""Jobs confined: each attack on POST /api/jobs, done over HTTP against a real app.

A job may read and write only inside the app's data roots (the recordings folder, the
jobs folder, `--data-root` folders): paths outside, `..` traversal, symlinks leading out,
an eval report over a saved episode, a reproduce run over the recordings folder and
oversized `--parallel` are answered 400 naming the argument, and nothing is queued or
touched. A flood of submissions meets 429 past the queue limit. A job left running by an
app killed with SIGKILL is stopped by the next app on the same jobs folder.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import shutil
import signal
import subprocess
import sys
import time
import urllib.error
import urllib.request
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import pytest

from robograsp.cli import build_parser
from robograsp.collect import CollectConfig, collect
from robograsp.errors import ConfigError
from teleop_app.app import TeleopApp
from teleop_app.config import AppConfig
from teleop_app.jobs.confine import DataRoots, PathRules
from teleop_app.jobs.errors import CommandNotAllowedError
from teleop_app.jobs.manager import MAX_PENDING, STOPPED_ON_RESTART, JobManager
from teleop_app.jobs.options import check_options, subparser
from teleop_app.jobs.procs import TERM_GRACE_S, boot_id, group_alive, proc_info
from tests.teleop_app.conftest import start_app


@pytest.fixture(scope="module")
def episodes(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("confined_episodes")
    collect(CollectConfig(task="pick_big", episodes=2, out=out, seed=3), progress=False)
    return out


@pytest.fixture
def app(tmp_path: Path, episodes: Path) -> Any:
    """A running app whose recordings folder holds two real episodes."""
    rec = tmp_path / "rec"
    rec.mkdir()
    for path in episodes.glob("*.hdf5"):
        shutil.copy2(path, rec / path.name)
    running = start_app(tmp_path)
    yield running
    running.stop()


def post(app: TeleopApp, command: list[str]) -> tuple[int, Any]:
    """POST /api/jobs as the app's own page would (JSON, its own Origin)."""
    origin = f"http://127.0.0.1:{app.cfg.xr_port}"
    req = urllib.request.Request(f"{origin}/api/jobs", method="POST",
                                 data=json.dumps({"command": command}).encode(),
                                 headers={"Content-Type": "application/json",
                                          "Origin": origin})
    try:
        with urllib.request.urlopen(req, timeout=60) as r:
            return r.status, json.load(r)
    except urllib.error.HTTPError as exc:
        return exc.code, json.load(exc)


def refused(app: TeleopApp, command: list[str], *words: str) -> str:
    """Assert `command` gets 400 naming `words`, and that no job was queued."""
    before = len(app.jobs.list())
    status, body = post(app, command)
    assert status == 400, (command, status, body)
    for word in words:
        assert word in body["error"], (word, body["error"])
    assert len(app.jobs.list()) == before, "a refused command was queued"
    return str(body["error"])


def digest(folder: Path) -> dict[str, str]:
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file() and not p.is_symlink()}


def train(data: Path | str, *extra: str) -> list[str]:
    return ["train", "--policy", "dp", "--data", str(data), "--preset", "quick",
            "--threads", "1", *extra]


# --- paths -----------------------------------------------------------------------------------
def test_paths_outside_the_roots_are_refused(app: TeleopApp, tmp_path: Path) -> None:
    rec = app.cfg.out
    outside = tmp_path / "outside"
    outside.mkdir()
    roots_error = "outside the app's data roots"
    refused(app, train(rec, "--out", "/etc/x"), "train --out", "/etc/x", roots_error)
    refused(app, train(rec, "--out", str(outside / "run")), "train --out", roots_error)
    refused(app, train(f"{rec}/../../../../../../../etc"), "train --data", "/etc", roots_error)
    refused(app, train(rec, "--ou", "/etc/x"), "train --out", roots_error)  # abbreviated
    refused(app, train(rec, "--backbone-weights", "/etc/passwd"), "--backbone-weights")
    refused(app, ["detector", "label", "/etc", "--weights", str(rec / "w.pt")],
            "detector label DIR", "/etc", roots_error)
    refused(app, ["detector", "label", str(rec), "--weights", str(outside / "best.pt")],
            "detector label --weights", roots_error)
    refused(app, ["detector", "train", "--data", "/etc/data.yaml"], "detector train --data")
    refused(app, ["detector", "train", "--data", str(rec / "d.yaml"), "--model", "/etc/m.yaml"],
            "detector train --model", roots_error)
    # A data.yaml inside the roots whose images live outside them.
    (rec / "d.yaml").write_text(f"path: {outside}\ntrain: images/train\nval: images/val\n")
    refused(app, ["detector", "train", "--data", str(rec / "d.yaml")], "path:", roots_error)
    refused(app, ["eval", "--checkpoint", "/etc", "--task", "pick_big"], "eval --checkpoint")
    refused(app, ["eval", "--checkpoint", str(rec), "--task", "pick_big", "--video",
                  str(outside)], "eval --video", roots_error)
    refused(app, ["reproduce", "--out", str(outside / "r")], "reproduce --out", roots_error)
    assert not any(outside.iterdir()) and not Path("/etc/x").exists()
    assert app.jobs.list() == []


def test_symlinks_leading_out_are_refused(app: TeleopApp, tmp_path: Path) -> None:
    rec = app.cfg.out.resolve()
    outside = tmp_path / "outside"
    outside.mkdir()
    (outside / "secret.txt").write_text("not for jobs")
    (rec / "link").symlink_to(outside, target_is_directory=True)
    refused(app, ["detector", "label", str(rec / "link"), "--weights", str(rec / "w.pt")],
            "detector label DIR", str(outside), "outside the app's data roots")
    # The link is inside a folder a job reads: found by the walk, not just at the top.
    refused(app, train(rec), "train --data", f"symlink {rec / 'link'}")
    refused(app, ["eval", "--checkpoint", str(rec / "run"), "--task", "pick_big", "--out",
                  str(rec / "link" / "report.json")], "eval --out", str(outside),
            "outside the app's data roots")
    (rec / "link").unlink()
    (rec / "escape.json").symlink_to(outside / "report.json")  # dangling, leads out
    refused(app, ["eval", "--checkpoint", str(rec / "run"), "--task", "pick_big", "--out",
                  str(rec / "escape.json")], "eval --out", "already exists")
    assert [p.name for p in outside.iterdir()] == ["secret.txt"]


def test_eval_out_never_overwrites_an_episode(app: TeleopApp) -> None:
    rec = app.cfg.out
    before = digest(rec)
    episode = min(rec.glob("*.hdf5"))
    refused(app, ["eval", "--checkpoint", str(rec / "run"), "--task", "pick_big", "--out",
                  str(episode)], "eval --out", str(episode), "already exists")
    (rec / "report.json").symlink_to(episode)  # the same through a link with a .json name
    refused(app, ["eval", "--checkpoint", str(rec / "run"), "--task", "pick_big", "--out",
                  str(rec / "report.json")], "eval --out", "already exists")
    (rec / "report.json").unlink()
    refused(app, ["eval", "--checkpoint", str(rec / "run"), "--task", "pick_big", "--out",
                  str(rec / "new.hdf5")], "eval --out", "must be a .json file")
    # Control: a new report file inside the roots is accepted (the job then fails on the
    # missing checkpoint) and the episodes are still byte for byte what they were.
    status, body = post(app, ["eval", "--checkpoint", str(rec / "run"), "--task", "pick_big",
                              "--out", str(rec / "report.json")])
    assert status == 201, body
    deadline = time.monotonic() + 120
    while app.jobs.get(body["id"]).state not in ("done", "failed"):
        assert time.monotonic() < deadline, app.jobs.get(body["id"])
        time.sleep(0.2)
    assert digest(rec) == before


def test_reproduce_cannot_delete_episodes(app: TeleopApp, tmp_path: Path,
                                          episodes: Path) -> None:
    rec = app.cfg.out
    before = digest(rec)
    refused(app, ["reproduce", "--out", str(rec)], "reproduce --out", "recordings folder")
    refused(app, ["reproduce", "--out", f"{rec}/"], "reproduce --out", "recordings folder")
    refused(app, ["reproduce", "--out", str(rec / "sub")], "reproduce --out", "recordings")
    # An earlier run's layout pointed at the recordings through a link, in the jobs folder.
    fake = app.cfg.jobs_folder / "fake_run"
    fake.mkdir(parents=True)
    (fake / "episodes").symlink_to(rec, target_is_directory=True)
    refused(app, ["reproduce", "--out", str(fake)], "reproduce --out", "symlink")
    # Episodes copied into the jobs folder (no reproduce run's stages/): not its own.
    shutil.copytree(episodes, app.cfg.jobs_folder / "copied" / "episodes" / "pick_big" / "x")
    refused(app, ["reproduce", "--out", str(app.cfg.jobs_folder / "copied")],
            "reproduce --out", "holds episodes")
    refused(app, ["reproduce", "--out", str(app.cfg.jobs_folder)], "reproduce --out",
            "data root itself")
    assert digest(rec) == before
    # Control: a new folder in the jobs folder is accepted (cancelled at once).
    status, body = post(app, ["reproduce", "--preset", "quick", "--out",
                              str(app.cfg.jobs_folder / "repro")])
    assert status == 201, body
    app.jobs.cancel(body["id"])
    assert digest(rec) == before


def test_core_bound_knobs_are_bounded(app: TeleopApp) -> None:
    cores = os.cpu_count() or 1
    jobs = str(app.cfg.jobs_folder / "repro")
    refused(app, ["reproduce", "--out", jobs, "--parallel", "512"], "reproduce --parallel",
            "512", f"1..{cores}", "cores")
    refused(app, ["reproduce", "--out", jobs, "--parallel", "0"], "reproduce --parallel")
    refused(app, train(app.cfg.out, "--threads", "512"), "train --threads", f"1..{cores}")
    refused(app, train(app.cfg.out, "--batch-size", "100000000"), "train --batch-size")
    refused(app, ["detector", "train", "--data", str(app.cfg.out), "--batch", "100000"],
            "detector train --batch")
    refused(app, train(app.cfg.out, "--device", "cuda; rm -rf /"), "train --device")


def test_unknown_options_fail_closed(tmp_path: Path) -> None:
    """An option `robograsp` grows later is refused until it is classified (real parser,
    one option added to it)."""
    rules = PathRules(DataRoots(tmp_path / "jobs", tmp_path / "rec"), tmp_path)
    for flag, kwargs, value in (("--cache-dir", {"type": Path}, "x"),
                                ("--name", {}, "x"), ("--workers", {"type": int}, "4")):
        parser = build_parser()
        subparser(parser, "train").add_argument(flag, **kwargs)
        ns = parser.parse_args(train(tmp_path / "rec", flag, value))
        with pytest.raises(CommandNotAllowedError, match=f"train {flag}: .*not .*yet"):
            check_options(parser, "train", ns, rules)
    ok = build_parser()
    check_options(ok, "train", ok.parse_args(train(tmp_path / "rec")), rules)  # control


def test_data_roots_are_checked_at_start(tmp_path: Path) -> None:
    for bad in (Path("/"), Path.home(), tmp_path / "missing"):
        with pytest.raises(ConfigError, match="--data-root"):
            AppConfig(data_roots=(bad,))
    assert AppConfig(data_roots=(tmp_path,)).data_roots == (tmp_path,)


# --- the queue -----------------------------------------------------------------------------
def test_a_flood_of_jobs_meets_429(tmp_path: Path, episodes: Path) -> None:
    app = start_app(tmp_path, data_roots=(episodes,))
    try:
        long = train(episodes, "--steps", "1000000")
        start = time.monotonic()
        with ThreadPoolExecutor(max_workers=20) as pool:
            answers = list(pool.map(lambda _: post(app, long), range(100)))
        elapsed = time.monotonic() - start
        codes = [status for status, _ in answers]
        accepted = codes.count(201)
        assert set(codes) <= {201, 429}, answers
        assert 0 < accepted <= MAX_PENDING and codes.count(429) >= 100 - MAX_PENDING, codes
        full = next(body for status, body in answers if status == 429)
        assert f"({MAX_PENDING})" in full["error"], full
        pending = [j for j in app.jobs.list() if j.state in ("queued", "running")]
        assert len(pending) <= MAX_PENDING
        print(f"100 POSTs in {elapsed:.2f} s: {accepted} accepted, {codes.count(429)} x 429")
    finally:
        app.stop()


# --- restart: a job a killed app left running ------------------------------------------------
MANAGER = """
import json, sys, time
from pathlib import Path
from teleop_app.jobs.manager import JobManager
jobs, rec, data = (Path(a) for a in sys.argv[1:4])
manager = JobManager(jobs, recordings=rec, data_roots=(data,))
manager.start()
job = manager.submit(json.loads(sys.argv[4]))
while manager.get(job.id).state != "running":
    time.sleep(0.05)
print(json.dumps(manager.get(job.id).to_json()), flush=True)
time.sleep(600)
"""


def test_restart_stops_the_job_a_killed_app_left_running(tmp_path: Path,
                                                          episodes: Path) -> None:
    jobs, rec = tmp_path / "runs", tmp_path / "rec"
    rec.mkdir()
    command = train(episodes, "--steps", "1000000")
    manager = subprocess.Popen(
        [sys.executable, "-c", MANAGER, str(jobs), str(rec), str(episodes), json.dumps(command)],
        stdout=subprocess.PIPE, text=True, start_new_session=True)
    pgid = None
    try:
        assert manager.stdout is not None
        job = json.loads(manager.stdout.readline())
        pgid = job["pgid"]
        assert pgid == job["pid"] and job["proc_start"] == proc_info(pgid).start
        assert job["boot_id"] == boot_id()
        os.kill(manager.pid, signal.SIGKILL)  # the app dies; its job does not
        manager.wait(timeout=10)
        time.sleep(0.5)
        assert group_alive(pgid), "the job died with its app: nothing to prove here"
        on_disk = json.loads((jobs / job["id"] / "job.json").read_text())
        assert on_disk["state"] == "running"

        start = time.monotonic()
        again = JobManager(jobs, recordings=rec, data_roots=(episodes,))
        assert time.monotonic() - start < TERM_GRACE_S + 3
        assert not group_alive(pgid), "the old job still runs, unseen"
        found = again.get(job["id"])
        assert found.state == "failed" and found.error == STOPPED_ON_RESTART, found
        on_disk = json.loads((jobs / job["id"] / "job.json").read_text())
        assert on_disk["state"] == "failed" and on_disk["error"] == STOPPED_ON_RESTART
    finally:
        if manager.poll() is None:
            manager.kill()
        if pgid is not None and group_alive(pgid):
            os.killpg(pgid, signal.SIGKILL)


def test_restart_leaves_a_reused_pid_alone(tmp_path: Path) -> None:
    """job.json says running as group G, but G's leader started at another time: a pid the
    kernel gave to another program. The new manager must not kill it."""
    other = subprocess.Popen(["sleep", "60"], start_new_session=True)
    try:
        info = proc_info(other.pid)
        assert info is not None
        folder = tmp_path / "runs" / "20250101-000000-abcdef"
        folder.mkdir(parents=True)
        (folder / "job.json").write_text(json.dumps({
            "id": folder.name, "command": ["train"], "kind": "train", "state": "running",
            "pid": other.pid, "pgid": other.pid, "proc_start": info.start - 100,
            "boot_id": boot_id(), "owner": [2**22 + 1, 0]}))
        again = JobManager(tmp_path / "runs")
        assert other.poll() is None and group_alive(other.pid)
        job = again.get(folder.name)
        assert job.state == "failed" and "left alone" in (job.error or ""), job
    finally:
        other.kill()
        other.wait()


def test_unknown_namespace_values_are_not_ignored(tmp_path: Path) -> None:
    """Every dest of each allowed subcommand is classified (guards the tables)."""
    from teleop_app.jobs.commands import ALLOWED
    from teleop_app.jobs.options import NUMBERS, PATHS, TEXT

    parser = build_parser()
    for kind in ALLOWED:
        for action in subparser(parser, kind)._actions:
            if isinstance(action, argparse._HelpAction) or action.nargs == 0 \
                    or action.choices is not None:
                continue
            known = ((kind, action.dest) in PATHS if action.type is Path
                     else action.dest in NUMBERS if action.type in (int, float)
                     else action.dest in TEXT)
            assert known, f"{kind} {action.dest} is not classified in jobs/options.py"
