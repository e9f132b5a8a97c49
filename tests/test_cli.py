"""The command lines as a user runs them: real processes, real HDF5 files."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import h5py
import pytest

BIN = Path(sys.executable).parent


def _run(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    env = {k: v for k, v in os.environ.items() if k != "DISPLAY"}
    return subprocess.run([str(BIN / args[0]), *args[1:]], capture_output=True, text=True,
                          timeout=600, cwd=cwd, env=env)


def test_collect_check_info_round_trip(tmp_path: Path) -> None:
    out = tmp_path / "demos"
    proc = _run("robograsp", "collect", "--task", "pick_goods", "--episodes", "4", "--out",
                str(out), "--seed", "7", "--json")
    assert proc.returncode == 0, proc.stderr
    summary = json.loads(proc.stdout.strip().splitlines()[-1])
    assert summary["task"] == "pick_goods" and summary["episodes"] == 4
    assert summary["successes"] == 4
    files = sorted(out.glob("*.hdf5"))
    assert len(files) == 4
    with h5py.File(files[0]) as f:
        assert f.attrs["source"] == "expert" and f.attrs["task"] == "pick_goods"
        assert len(f.attrs["prompt_box"]) == 6  # pick_goods is prompted
        assert f["observations/grasp_box"][0, 5] == 1.0

    check = _run("robograsp", "dataset", "check", str(out), "--json")
    assert check.returncode == 0, check.stdout + check.stderr
    info = json.loads(_run("robograsp", "dataset", "info", str(out), "--json").stdout)
    assert info["episodes"] == 4
    assert set(info["targets"]) == {"chocolate_bar", "biscuit_pack", "mnm_box", "tissue_pack"}


def test_dataset_check_names_the_corrupt_file_and_leaves_the_rest(tmp_path: Path) -> None:
    out = tmp_path / "demos"
    assert _run("robograsp", "collect", "--task", "pick_big", "--episodes", "2", "--out",
                str(out)).returncode == 0
    good, bad = sorted(out.glob("*.hdf5"))
    before = good.read_bytes()
    bad.write_bytes(bad.read_bytes()[: bad.stat().st_size // 2])
    check = _run("robograsp", "dataset", "check", str(out))
    assert check.returncode == 1
    assert bad.name in check.stdout and "1 good, 1 bad" in check.stdout
    assert "Traceback" not in check.stdout + check.stderr
    assert good.read_bytes() == before


def test_bad_options_give_one_line_errors(tmp_path: Path) -> None:
    proc = _run("robograsp", "collect", "--task", "pick_cup", "--target", "teapot",
                "--episodes", "1", "--out", str(tmp_path))
    assert proc.returncode == 2
    assert "teapot" in proc.stderr and "grey_mug" in proc.stderr
    assert "Traceback" not in proc.stderr
    assert not list(tmp_path.iterdir()), "a rejected command must write nothing"


def test_teleop_app_sim_prints_urls_serves_status_and_quits_on_sigterm(tmp_path: Path) -> None:
    import signal
    import socket
    import time
    import urllib.error
    import urllib.request

    ports = []
    for _ in range(2):
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            ports.append(s.getsockname()[1])
    env = {k: v for k, v in os.environ.items() if k != "DISPLAY"}
    proc = subprocess.Popen(
        [str(BIN / "teleop-app"), "--sim", "--task", "pick_goods", "--port", str(ports[0]),
         "--xr-port", str(ports[1]), "--xr-http", "--out", str(tmp_path / "rec"),
         "--cert-dir", str(tmp_path / "certs")],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)
    try:
        lines = []
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            line = proc.stdout.readline()
            lines.append(line)
            if "recording to" in line:
                break
        text = "".join(lines)
        assert f"http://127.0.0.1:{ports[0]}/" in text and f":{ports[1]}/" in text, text
        # A token even on loopback by default (other users of the machine): in the URLs.
        found = re.search(r"\?token=([A-Za-z0-9_\-]+)", text)
        assert found, text
        token = found.group(1)
        with pytest.raises(urllib.error.HTTPError) as refused:
            urllib.request.urlopen(f"http://127.0.0.1:{ports[1]}/api/status")
        assert refused.value.code == 401
        with urllib.request.urlopen(
                f"http://127.0.0.1:{ports[1]}/api/status?token={token}") as r:
            status = json.loads(r.read())
        assert status["task"] == "pick_goods" and not status["recording"]
        # The dashboard: the token is traded for a cookie, as in a browser.
        browser = urllib.request.build_opener(urllib.request.HTTPCookieProcessor())
        with browser.open(f"http://127.0.0.1:{ports[0]}/?token={token}") as r:
            assert r.status == 200 and "token" not in r.url
        # torch loads with the first policy run, not with the app: it cost every start
        # about 2.5 s (the policy runner imported the checkpoint module, and torch with it).
        mapped = Path(f"/proc/{proc.pid}/maps").read_text()
        assert "libtorch" not in mapped, "teleop-app loaded torch before any policy run"
    finally:
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=20) == 0


def test_headless_opencv_imports_without_a_display() -> None:
    env = {k: v for k, v in os.environ.items() if k != "DISPLAY"}
    code = "import cv2; b = cv2.getBuildInformation(); print(b[b.index('GUI'):].split()[1])"
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          env=env, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "NONE", "the GUI build of OpenCV won: reinstall the headless one"


def test_the_command_line_loads_torch_only_for_the_commands_that_need_it() -> None:
    """Every `robograsp` command parses the whole command line first: an import of torch
    there (through `robograsp eval`'s default seed) took `robograsp --help`, `collect` and
    `dataset check` 5 s to start instead of half a second."""
    probe = ("import sys; from robograsp.cli import build_parser; build_parser(); "
             "print(' '.join(m for m in ('torch', 'ultralytics') "
             "if m in sys.modules))")
    proc = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split() == [], f"building the parser imported {proc.stdout.strip()}"
