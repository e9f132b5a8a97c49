"""Start-up scan of the recordings folder: episodes a crash left half-written are moved aside.

An `EpisodeWriter` writes `<name>.hdf5.partial` and publishes `<name>.hdf5` only once the
file is complete and fsync'ed, so after `kill -9`, a power cut or a full disk the folder
holds good episodes plus, at most, one `.partial` per recorder that died. On start the app
moves every *abandoned* partial file into `<out>/quarantine/` (keeping its `.hdf5.partial`
name, so dataset tools still list it as incomplete and never as an episode) with a JSON
note beside it saying what was found, and shows a notice on the dashboard and in
`/api/status`. Nothing is deleted: an operator may still salvage frames from a quarantined
file by hand. The recorder uses the same move (`quarantine_file`) for the episode of a
writer process that died, hung or was killed while the app ran.

A partial file is *live*, and left alone, while a writer has it open: HDF5 holds an
exclusive `flock` on every file it has open for writing (released by the kernel when the
process dies), so a second app recording into the same folder is never disturbed. Where
HDF5 file locking is switched off (`HDF5_USE_FILE_LOCKING=FALSE`, e.g. on NFS) a partial
file modified in the last `LIVE_WINDOW_S` seconds also counts as live.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import json
import os
import secrets
import time
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path

import h5py

from robograsp.data import schema
from robograsp.data.layout import QUARANTINE_DIR

NOTE_SUFFIX = ".json"
LIVE_WINDOW_S = 30.0  # [s] only used where HDF5 file locking is off


@dataclass(frozen=True)
class QuarantinedEpisode:
    """One abandoned recording: where it was, where it is now, what could be read.

    steps: frames readable from the file (-1 when HDF5 cannot open it at all).
    """

    original: Path
    moved_to: Path
    size_bytes: int
    steps: int
    reason: str


@dataclass
class RecoveryReport:
    quarantined: list[QuarantinedEpisode] = field(default_factory=list)
    live: list[Path] = field(default_factory=list)  # partial files another writer holds
    errors: list[str] = field(default_factory=list)  # files that could not be moved

    @property
    def notice(self) -> str:
        """One line for the dashboard and /api/status ("" when there is nothing to say)."""
        parts = []
        if self.quarantined:
            n = len(self.quarantined)
            where = self.quarantined[0].moved_to.parent
            parts.append(f"{n} unfinished episode{'s' if n > 1 else ''} from an earlier "
                         f"crash moved to {where} (not part of the dataset)")
        if self.errors:
            parts.append(f"could not quarantine: {'; '.join(self.errors)}")
        return " · ".join(parts)

    def to_json(self) -> dict[str, object]:
        return {"quarantined": [str(q.moved_to) for q in self.quarantined],
                "live_partial": [str(p) for p in self.live], "errors": list(self.errors),
                "notice": self.notice}


def _locking_disabled() -> bool:
    return os.environ.get("HDF5_USE_FILE_LOCKING", "").upper() in ("FALSE", "0", "NO")


def is_live(path: Path, now: float | None = None) -> bool:
    """Whether a writer (this process or another) still has `path` open for writing."""
    try:
        fd = os.open(path, os.O_RDONLY)
    except FileNotFoundError:
        return False
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            if exc.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                return True
            raise
        fcntl.flock(fd, fcntl.LOCK_UN)
    finally:
        os.close(fd)
    if _locking_disabled():
        age = (time.time() if now is None else now) - path.stat().st_mtime
        return age < LIVE_WINDOW_S
    return False


def readable_steps(path: Path) -> int:
    """Frames HDF5 can read back from a partial file (shortest per-step dataset), or -1."""
    try:
        with h5py.File(path, "r", locking=False) as f:
            lengths = [f[name].shape[0] for name in (schema.TIMESTAMPS, schema.ACTION)
                       if name in f]
            return min(lengths) if lengths else 0
    except (OSError, KeyError, ValueError):
        return -1


def _free_name(folder: Path, name: str) -> Path:
    candidate = folder / name
    while candidate.exists() or candidate.with_name(candidate.name + NOTE_SUFFIX).exists():
        stem = name[: -len(schema.FILE_SUFFIX + schema.PARTIAL_SUFFIX)]
        candidate = folder / f"{stem}_{secrets.token_hex(3)}{schema.FILE_SUFFIX}" \
                             f"{schema.PARTIAL_SUFFIX}"
    return candidate


def quarantine_file(partial: Path, out_dir: Path, reason: str) -> QuarantinedEpisode:
    """Move one partial file into `out_dir/quarantine/` with a JSON note beside it.

    `reason` says why, the note adds the frames readable now. Used by the start-up scan and
    by the recorder for a writer that died, hung or was killed mid-episode (its file is
    then no longer open anywhere). Raises OSError when the file cannot be moved.
    """
    steps = readable_steps(partial)
    size = partial.stat().st_size
    folder = out_dir / QUARANTINE_DIR
    folder.mkdir(exist_ok=True)
    target = _free_name(folder, partial.name)
    reason = f"{reason}; " + ("HDF5 cannot open the file" if steps < 0
                              else f"{steps} frames readable")
    note = {"original": str(partial), "size_bytes": size, "steps": steps,
            "reason": reason, "found": datetime.now(timezone.utc).isoformat()}
    os.rename(partial, target)  # same folder tree: atomic, never copies
    target.with_name(target.name + NOTE_SUFFIX).write_text(json.dumps(note, indent=1))
    with contextlib.suppress(OSError):
        fd = os.open(out_dir, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
    return QuarantinedEpisode(partial, target, size, steps, reason)


def quarantine_abandoned(out_dir: Path) -> RecoveryReport:
    """Move every abandoned `*.hdf5.partial` directly in `out_dir` into `out_dir/quarantine/`.

    Never raises for a single file: problems are listed in the report's `errors`.
    """
    report = RecoveryReport()
    out_dir = Path(out_dir)
    if not out_dir.is_dir():
        return report
    pattern = f"*{schema.FILE_SUFFIX}{schema.PARTIAL_SUFFIX}"
    for partial in sorted(out_dir.glob(pattern)):
        try:
            if is_live(partial):
                report.live.append(partial)
                continue
            report.quarantined.append(quarantine_file(
                partial, out_dir,
                "the recorder stopped before saving (crash, kill or power loss)"))
        except OSError as exc:
            report.errors.append(f"{partial.name}: {exc}")
    return report
