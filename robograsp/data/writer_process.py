"""EpisodeWriter in a child process, so that a failing disk cannot take the app down.

After a failed write (a full disk, a file-size limit, an I/O error) HDF5 2.0 / h5py 3.16 is
not safe to use in the same process: tearing down the broken file can segfault. The app moves
a physical arm, so its process must outlive any disk. `WriterProcess` runs the ordinary
`EpisodeWriter` in a child process and `RemoteEpisodeWriter` mirrors its interface; a child
that crashes only costs the episode it was writing (its partial file is deleted), and the
next episode starts a fresh child.

The child is `python -m robograsp.data.writer_process FD`, talking over a socket pair, not a
`multiprocessing` process: spawn re-runs the parent's main module in the child, and a
user's script that starts the app at top level (no `__main__` guard, or a script read from
stdin) would start a second app there.

The child ignores SIGINT (a Ctrl-C in the app's terminal reaches the whole process group; the
app decides what happens to the episode) and exits when the app's end of the pipe closes,
leaving an unfinished `.partial` for the start-up recovery (teleop_app/recording/recovery.py)
to quarantine.

A child that stops running (SIGSTOP, a frozen cgroup) is told apart from a slow one by a
heartbeat (robograsp/data/heartbeat.py): after `STALL_S` without a beat during a request
`on_stall` is called once, and the request keeps waiting, since a resumed child answers and
loses nothing. Only `STALL_KILL_S` without a beat, or `kill()` from another thread, ends it.
A request never waits on a child that beats for longer than its limit, except a save,
which may legitimately take long on a slow disk. Callers that must never wait (an event
loop, a lock holder) hand requests to a thread of their own (teleop_app's recorder does).
"""

from __future__ import annotations

import errno
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Mapping
from multiprocessing.connection import Connection
from pathlib import Path
from typing import Any

from robograsp.data.heartbeat import (
    STALL_KILL_S,
    STALL_S,
    Heartbeat,
    StallHandler,
    Watch,
    recv_watched,
    send_watched,
    start_beating,
)
from robograsp.data.meta import AttrValue, CameraInfo, EpisodeMeta
from robograsp.errors import EpisodeError, RoboGraspError

REPLY_TIMEOUT_S = 30.0  # [s] a beating child that takes longer for one step is hung
SAVE_TIMEOUT_S = 600.0  # [s] a save closes and fsyncs the whole file: slow disks are slow
_READY_TIMEOUT_S = 60.0  # spawning imports h5py and OpenCV
__all__ = ["REPLY_TIMEOUT_S", "SAVE_TIMEOUT_S", "STALL_KILL_S", "STALL_S",
           "RemoteEpisodeWriter", "WriterProcess", "WriterProcessError"]


class WriterProcessError(OSError):
    """The writer child died or hung; the episode it was writing is lost, nothing else."""


# --- the child --------------------------------------------------------------------------
def _pack(exc: BaseException) -> tuple[str, str, int | None, str]:
    if isinstance(exc, OSError):
        return ("err", "os", exc.errno, exc.strerror or str(exc))
    if isinstance(exc, EpisodeError):
        return ("err", "episode", None, str(exc))
    if isinstance(exc, RoboGraspError):
        return ("err", type(exc).__name__, None, str(exc))
    return ("err", "other", None, f"{type(exc).__name__}: {exc}")


def _serve(conn: Connection) -> None:
    """Child main loop: one request, one reply, until the app closes the pipe."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    from robograsp.data.writer import EpisodeWriter  # imported here: the child's cost only

    writer: EpisodeWriter | None = None
    conn.send(("ok", "ready"))
    while True:
        try:
            op, args = conn.recv()
        except (EOFError, OSError):
            return  # the app is gone; an unfinished partial is left for recovery
        try:
            result: Any = None
            if op == "open":
                writer = EpisodeWriter(*args)
                result = str(writer.path)
            elif writer is None:
                raise RoboGraspError(f"episode writer: {op} without an open episode")
            elif op == "step":
                writer.add_step(**args)
            elif op == "save":
                result = str(writer.save(*args))
                writer = None
            elif op == "discard":
                w, writer = writer, None
                w.discard()
            else:
                raise RoboGraspError(f"episode writer: unknown request {op!r}")
            conn.send(("ok", result))
        except BaseException as exc:  # noqa: BLE001 - every failure goes back to the app
            conn.send(_pack(exc))


# --- the app side -----------------------------------------------------------------------
def _unpack(reply: tuple[Any, ...]) -> Any:
    if reply[0] == "ok":
        return reply[1]
    _, kind, code, message = reply
    if kind == "os":
        return OSError(code, message) if code else OSError(message)
    return RoboGraspError(message)


def _died(when: str, code: int | None) -> WriterProcessError:
    how = f" (exit code {code})" if code is not None else ""
    return WriterProcessError(errno.EIO, f"the episode writer process died{how} {when}")


class WriterProcess:
    """One long-lived writer child per recorder (a fresh interpreter, never forked: the app
    is full of threads); `open()` starts an episode in it, respawning the child if the last
    one died."""

    def __init__(self, on_stall: StallHandler | None = None) -> None:
        """on_stall: called (on the requesting thread, once per request) with a one-line
        reason when the child has not beaten for STALL_S while a request waits."""
        self._proc: subprocess.Popen[bytes] | None = None
        self._conn: Connection | None = None
        self._beats: Heartbeat | None = None
        self._lock = threading.Lock()
        self._ready = False
        self._on_stall = on_stall
        self._watch: Watch | None = None  # the waiting request's
        self._killed: str | None = None  # why kill() ended the current child

    def start(self) -> None:
        """Spawn the child now (it takes a moment), so the first episode starts at once."""
        with self._lock:
            self._ensure_started()

    def _ensure_started(self) -> None:
        if self._alive():
            return
        self._reap()
        ours, theirs = socket.socketpair()
        beats = Heartbeat()
        try:
            with theirs:  # only the child keeps its end open: its exit is our EOF
                proc = subprocess.Popen(
                    [sys.executable, "-m", "robograsp.data.writer_process",
                     str(theirs.fileno()), str(beats.fd)],
                    pass_fds=(theirs.fileno(), beats.fd), stdin=subprocess.DEVNULL)
        finally:
            beats.close_fd()
        self._proc, self._conn, self._ready = proc, Connection(ours.detach()), False
        self._beats, self._killed = beats, None

    def _alive(self) -> bool:
        return self._proc is not None and self._proc.poll() is None

    def _wait(self, timeout: float) -> None:
        assert self._proc is not None
        try:
            self._proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            pass

    def _reap(self, grace: float = 2.0) -> None:
        """Close our end (a healthy child exits on EOF), wait `grace` s, then kill."""
        if self._conn is not None:
            self._conn.close()
        if self._proc is not None:
            self._wait(grace)
            if self._alive():
                self._proc.kill()
                self._wait(5.0)
        self._proc = self._conn = None

    @property
    def pid(self) -> int | None:
        return self._proc.pid if self._proc is not None else None

    @property
    def stalled_for(self) -> float:
        """Seconds without a heartbeat while a request waits (0.0 when none waits, or the
        child has not beaten yet). Any thread; never blocks."""
        watch = self._watch
        since = watch.moved_at if watch is not None else None
        return 0.0 if since is None else max(0.0, time.monotonic() - since)

    def kill(self, reason: str) -> None:
        """SIGKILL the child from any thread, without the request lock (a stopped child
        holds it through the waiting request): that request then raises
        WriterProcessError naming `reason`, and its partial file is left on disk."""
        proc = self._proc
        if proc is not None and proc.poll() is None:
            self._killed = reason
            proc.kill()

    def call(self, op: str, args: Any, pid: int | None = None) -> Any:
        """Send one request and wait for its reply; raises what the child raised, or
        WriterProcessError when the child died or stopped answering (it is then killed).

        pid: the child the request belongs to (an episode lives in one child); None starts
        a child if there is none (for "open")."""
        with self._lock:
            if pid is None:
                self._ensure_started()
            elif pid != self.pid or not self._alive():
                raise _died(f"before {op}", self._proc.returncode
                            if self._proc is not None and pid == self.pid else None)
            assert self._conn is not None
            try:
                assert self._beats is not None
                if not self._ready:
                    self._watch = Watch(self._beats, "start-up", _READY_TIMEOUT_S,
                                        self._on_stall)
                    recv_watched(self._conn, self._watch)
                    self._ready = True
                limit = SAVE_TIMEOUT_S if op == "save" else REPLY_TIMEOUT_S
                self._watch = Watch(self._beats, op, limit, self._on_stall)
                send_watched(self._conn, (op, args), self._watch)
                result = _unpack(recv_watched(self._conn, self._watch))
            except (EOFError, OSError, TimeoutError) as exc:
                if self._proc is not None and not isinstance(exc, TimeoutError):
                    self._wait(0.5)  # a closed pipe: the exit code is coming
                code = self._proc.poll() if self._proc is not None else None
                killed = self._killed
                self._reap(grace=0.0)  # dead, or hung: no waiting
                if killed is not None:
                    raise WriterProcessError(
                        errno.EIO, f"the episode writer process was killed during {op}: "
                        f"{killed}") from exc
                if code is None:
                    raise WriterProcessError(
                        errno.EIO, f"the episode writer process stopped answering during "
                        f"{op} ({exc})") from exc
                raise _died(f"during {op}", code) from exc
            finally:
                self._watch = None
        if isinstance(result, BaseException):
            raise result
        return result

    def open(self, out_dir: Path, meta: EpisodeMeta, cameras: Mapping[str, CameraInfo],
             predictions: bool = False, human_marks: bool = False,
             obbs: bool = False, obb_predictions: bool = False) -> RemoteEpisodeWriter:
        """Start an episode in the child; same arguments and errors as EpisodeWriter()."""
        path = self.call("open", (Path(out_dir), meta, dict(cameras), predictions,
                                  human_marks, obbs, obb_predictions))
        assert self.pid is not None
        return RemoteEpisodeWriter(self, Path(path), self.pid)

    def close(self, timeout: float = 5.0) -> None:
        """End the child (an open episode in it stays a `.partial`: discard it first).
        A request still waiting after `timeout` s is ended by killing the child."""
        if not self._lock.acquire(timeout=timeout):
            self.kill("the app is closing and the writer did not answer")
            if not self._lock.acquire(timeout=timeout):
                return
        try:
            self._reap()
        finally:
            self._lock.release()


class RemoteEpisodeWriter:
    """EpisodeWriter's interface (add_step / save / discard / path / len) over the pipe."""

    def __init__(self, process: WriterProcess, path: Path, pid: int) -> None:
        self._process = process
        self._pid = pid
        self._path = path
        self._n_steps = 0
        self._done = False

    @property
    def path(self) -> Path:
        return self._path

    def __len__(self) -> int:
        return self._n_steps

    def add_step(self, **step: Any) -> None:
        self._process.call("step", step, self._pid)
        self._n_steps += 1

    def save(self, success: bool, extra_attrs: Mapping[str, AttrValue] | None = None) -> Path:
        """As EpisodeWriter.save. If the child dies or is killed meanwhile the partial file
        is left where it is: it may be complete already (closed, fsync'ed, not yet
        renamed), so it is the caller's to quarantine, never deleted here (nor by a
        later discard())."""
        try:
            self._path = Path(self._process.call("save", (success, extra_attrs), self._pid))
        except WriterProcessError:
            self._done = True
            raise
        self._done = True
        return self._path

    def discard(self, keep_if_lost: bool = False) -> None:
        """Close and delete the partial file; works whether or not the child survived.
        keep_if_lost: if the child dies or is killed before it has closed the file, leave
        the file and raise WriterProcessError (an app closing with a stopped writer
        quarantines what it wrote rather than lose it)."""
        if self._done:
            return
        self._done = True
        lost: WriterProcessError | None = None
        try:
            self._process.call("discard", None, self._pid)
        except WriterProcessError as exc:  # e.g. HDF5 crashed closing the broken file
            lost = exc
        finally:
            if lost is None or not keep_if_lost:
                self._path.unlink(missing_ok=True)
        if lost is not None and keep_if_lost:
            raise lost


if __name__ == "__main__":  # the child: python -m robograsp.data.writer_process FD [BEAT_FD]
    if len(sys.argv) > 2:
        start_beating(int(sys.argv[2]))
    _serve(Connection(int(sys.argv[1])))
