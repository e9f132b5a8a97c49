"""Real processes for the reliability tests: `teleop-app` started as a subprocess and driven
over its own API (keyboard messages on /ws, /api/status), and episode-writer workers."""

from __future__ import annotations

import json
import os
import resource
import signal
import subprocess
import sys
import threading
import time
import urllib.error
import urllib.request
from pathlib import Path
from typing import Any

import aiohttp

from tests.teleop_app.conftest import free_port, run_async

ROOT = Path(__file__).resolve().parents[2]
BANNER_END = "recording to"  # the last line of teleop-app's start-up banner
# Run teleop-app's main() with every Python logger at DEBUG, so a test sees all it logs.
DEBUG_MAIN = ("import logging, sys; logging.basicConfig(level=logging.DEBUG); "
              "from teleop_app.cli import main; sys.exit(main(sys.argv[1:]))")


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env.setdefault("MUJOCO_GL", "egl")
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    return env


def _limit_file_size(limit: int) -> None:
    # Python ignores SIGXFSZ, so a write past the limit fails with EFBIG instead of killing.
    resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))


class AppProcess:
    """`teleop-app --sim` on free ports in its own process; stdout+stderr go to a file.

    file_size_limit: RLIMIT_FSIZE for the process [bytes] (a "disk" that fills up).
    """

    def __init__(self, tmp: Path, out: Path, *, token: str | None = None,
                 host: str = "127.0.0.1", fps: float = 20.0, debug_logging: bool = False,
                 file_size_limit: int | None = None, extra_args: tuple[str, ...] = (),
                 token_via: str = "file") -> None:
        """token_via: how a given `token` reaches the app, "file" (--token-file) or "env"
        ($ROBOGRASP_TOKEN)."""
        self.out = out
        self.token = token
        self.port, self.xr_port = free_port(), free_port()
        self.log_path = tmp / f"app-{self.xr_port}.log"
        args = ["--sim", "--task", "pick_big", "--xr-http", "--host", host,
                "--port", str(self.port), "--xr-port", str(self.xr_port), "--out", str(out),
                "--cert-dir", str(tmp / "certs"), "--fps", str(fps),
                "--jobs-dir", str(tmp / "jobs")]
        env = _env()
        if token is not None and token_via == "env":
            env["ROBOGRASP_TOKEN"] = token
        elif token is not None:  # from a file, as a lab would (--token shows in `ps`)
            token_file = tmp / f"token-{self.xr_port}"
            token_file.write_text(token + "\n")
            token_file.chmod(0o600)
            args += ["--token-file", str(token_file)]
        elif host in ("127.0.0.1", "localhost", "::1"):
            args.append("--no-token")  # else teleop-app makes one; test_access reads it
        args += list(extra_args)
        cmd = ([sys.executable, "-c", DEBUG_MAIN, *args] if debug_logging
               else [sys.executable, "-m", "teleop_app.cli", *args])
        self._log = open(self.log_path, "wb")
        preexec = (lambda: _limit_file_size(file_size_limit)) if file_size_limit else None
        # Output through a pipe (copied to the log here): a pipe is not subject to the
        # child's file-size limit, a log file would be.
        self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                     stdin=subprocess.DEVNULL, cwd=ROOT, env=env,
                                     preexec_fn=preexec)
        self._copier = threading.Thread(target=self._copy_output, daemon=True)
        self._copier.start()
        self._wait_ready()

    def _copy_output(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self._log.write(line)
            self._log.flush()

    # --- process ------------------------------------------------------------------------
    def log(self) -> str:
        return self.log_path.read_text(errors="replace")

    def _wait_ready(self, timeout: float = 90.0) -> None:
        deadline = time.monotonic() + timeout
        while BANNER_END not in self.log():
            if self.proc.poll() is not None:
                raise RuntimeError(f"teleop-app exited with {self.proc.returncode}:\n"
                                   f"{self.log()}")
            if time.monotonic() > deadline:
                self.kill()
                raise TimeoutError(f"teleop-app did not start:\n{self.log()}")
            time.sleep(0.1)

    @property
    def pid(self) -> int:
        return self.proc.pid

    def alive(self) -> bool:
        return self.proc.poll() is None

    def kill(self) -> None:
        """SIGKILL: no handler runs, no file is closed (what a crash or power cut does)."""
        if self.alive():
            self.proc.send_signal(signal.SIGKILL)
        self.proc.wait(timeout=10)
        self._copier.join(timeout=5)

    def stop(self) -> int:
        """SIGTERM, the app's clean shutdown; returns the exit code."""
        if self.alive():
            self.proc.send_signal(signal.SIGTERM)
        try:
            code = self.proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            self.kill()
            return -9
        self._copier.join(timeout=5)
        return code

    # --- API ----------------------------------------------------------------------------
    @property
    def base(self) -> str:
        return f"http://127.0.0.1:{self.xr_port}"

    def _query(self) -> str:
        return f"?token={self.token}" if self.token else ""

    def status(self) -> dict[str, Any]:
        with urllib.request.urlopen(f"{self.base}/api/status{self._query()}",
                                    timeout=5) as r:
            return json.loads(r.read())

    def press(self, key: str = " ") -> None:
        """One key press on the keyboard page's WebSocket (space toggles recording)."""
        async def send() -> None:
            async with aiohttp.ClientSession() as s:
                async with s.ws_connect(f"{self.base}/ws{self._query()}") as ws:
                    await ws.send_str(json.dumps({"v": 1, "type": "key", "key": key}))
                    await ws.receive(timeout=5)  # a status message: the press was read
        run_async(send())

    def wait_for(self, predicate: Any, timeout: float = 30.0) -> dict[str, Any]:
        deadline = time.monotonic() + timeout
        while True:
            s = self.status()
            if predicate(s):
                return s
            if time.monotonic() > deadline:
                raise TimeoutError(f"status never matched: {s}")
            time.sleep(0.05)

    def record(self, frames: int) -> dict[str, Any]:
        """Start an episode and wait until it holds `frames` frames."""
        self.press(" ")
        return self.wait_for(lambda s: s["recording"] and s["frames"] >= frames)

    def save(self) -> dict[str, Any]:
        saved = self.status()["episodes_saved"]
        self.press(" ")
        return self.wait_for(lambda s: not s["recording"] and s["episodes_saved"] > saved)


class _NoRedirect(urllib.request.HTTPRedirectHandler):
    def redirect_request(self, *args: object, **kwargs: object) -> None:
        return None  # a redirect (a page trading ?token= for its cookie) is the answer


def http_status(url: str, headers: dict[str, str] | None = None,
                method: str = "GET", body: bytes | None = None) -> int:
    """The status of one request (redirects not followed; a body is sent as JSON, as the
    app's own pages send actions)."""
    headers = dict(headers or {})
    if body is not None:
        headers.setdefault("Content-Type", "application/json")
    req = urllib.request.Request(url, headers=headers, method=method, data=body)
    try:
        with urllib.request.build_opener(_NoRedirect).open(req, timeout=5) as r:
            return int(r.status)
    except urllib.error.HTTPError as exc:
        return int(exc.code)


def writer_worker(out: Path, worker: str, episodes: int, *, collide: bool = False,
                  start_at: float | None = None,
                  file_size_limit: int | None = None) -> subprocess.Popen[bytes]:
    """`tests/reliability/episode_worker.py` in its own process (see there)."""
    cmd = [sys.executable, "-m", "tests.reliability.episode_worker", str(out), worker,
           str(episodes)]
    if collide:
        cmd.append("--collide")
    if start_at is not None:
        cmd += ["--start-at", repr(start_at)]
    preexec = (lambda: _limit_file_size(file_size_limit)) if file_size_limit else None
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=ROOT,
                            env=_env(), preexec_fn=preexec)
