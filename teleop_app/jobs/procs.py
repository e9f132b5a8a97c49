"""Jobs' process groups: who they are, whether they live, how they end.

Each job leads its own session (`start_new_session=True`), so its process-group id is its
pid, and everything it starts (reproduce's train / eval subprocesses) is in that group.
job.json records the group with the leader's start time (`/proc/<pid>/stat` field 22,
clock ticks since boot) and the boot id: a pid the kernel has since given to another
program, or a group from before a reboot, is then never mistaken for the job's.
"""

from __future__ import annotations

import os
import signal
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path

TERM_GRACE_S = 5.0  # SIGTERM, then SIGKILL after this long [s]
PROC = Path("/proc")


@dataclass(frozen=True)
class ProcInfo:
    pid: int
    pgid: int
    start: int  # clock ticks after boot
    state: str  # R, S, D, Z, ...


def proc_info(pid: int) -> ProcInfo | None:
    """`/proc/<pid>/stat` of a process, or None where it is gone (or no /proc)."""
    try:
        text = (PROC / str(pid) / "stat").read_text()
    except (OSError, ValueError):
        return None
    # "pid (comm) state ppid pgrp ...": comm may hold spaces and parentheses.
    fields = text[text.rfind(")") + 2:].split()
    try:
        return ProcInfo(pid, int(fields[2]), int(fields[19]), fields[0])
    except (IndexError, ValueError):
        return None


def boot_id() -> str | None:
    try:
        return (PROC / "sys" / "kernel" / "random" / "boot_id").read_text().strip()
    except OSError:
        return None


def members(pgid: int) -> list[ProcInfo]:
    """The live processes of group `pgid` (zombies are dead: they only wait to be reaped,
    which an orphan's new parent may never do)."""
    found = []
    for entry in PROC.iterdir():
        if entry.name.isdigit():
            info = proc_info(int(entry.name))
            if info is not None and info.pgid == pgid and info.state != "Z":
                found.append(info)
    return found


def group_alive(pgid: int) -> bool:
    """Whether any live process of process group `pgid` still exists."""
    if PROC.joinpath("self", "stat").exists():
        return bool(members(pgid))
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def signal_group(pgid: int, sig: int) -> None:
    try:
        os.killpg(pgid, sig)
    except (ProcessLookupError, PermissionError):
        pass


def kill_group(proc: subprocess.Popen[bytes]) -> None:
    """SIGTERM a job's process group (its pid), SIGKILL what is left after TERM_GRACE_S,
    and reap the leader."""
    pgid = proc.pid
    signal_group(pgid, signal.SIGTERM)
    deadline = time.monotonic() + TERM_GRACE_S
    while time.monotonic() < deadline:
        proc.poll()  # reap the leader, or its zombie keeps the group "alive"
        if not group_alive(pgid):
            break
        time.sleep(0.05)
    else:
        signal_group(pgid, signal.SIGKILL)
    proc.wait()


def stop_orphan(pgid: int, start: int | None, boot: str | None) -> str:
    """End a job group left running by an app that died, if it is still that group.

    Returns "stopped" (it was alive and is gone now), "gone" (nothing of it was left) or
    "foreign" (the group id now belongs to processes started before the job, or the
    leader's start time differs: a reused pid, left alone).
    """
    if start is None or boot is None or boot != boot_id():
        return "gone"  # no identity to match, or a reboot since: nothing of it survived
    live = members(pgid)
    if not live:
        return "gone"
    if any(m.start < start or (m.pid == pgid and m.start != start) for m in live):
        return "foreign"
    signal_group(pgid, signal.SIGTERM)
    for sig, wait_s in ((signal.SIGKILL, TERM_GRACE_S), (None, 2.0)):
        deadline = time.monotonic() + wait_s
        while members(pgid) and time.monotonic() < deadline:
            time.sleep(0.05)
        if not members(pgid):
            return "stopped"
        if sig is not None:
            signal_group(pgid, sig)
    return "stopped"
