"""One episode on its way through the recorder, and the helpers for one that failed.

An `Episode` is created by `Recorder.start` on the caller's thread and from then on filled
in by the recorder's own thread only (writer, frames, result). Callers read it, or wait on
`done`, always with a bound (`Recorder.wait`): the writer behind it may be stalled.
"""

from __future__ import annotations

import contextlib
import os
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from robograsp.data.meta import CameraInfo, EpisodeMeta
from robograsp.data.writer import EpisodeWriter
from robograsp.data.writer_process import RemoteEpisodeWriter, WriterProcessError
from robograsp.errors import RoboGraspError
from teleop_app.recording.recovery import quarantine_file

Writer = EpisodeWriter | RemoteEpisodeWriter
HumanMark = Callable[[], bool]  # policy runs: has the operator taken over right now?
# What closing a file on a full disk can raise (h5py turns some HDF5 failures into
# RuntimeError); the partial file is unlinked regardless.
CLEANUP_ERRORS = (OSError, RuntimeError, RoboGraspError)


@dataclass(eq=False)
class Episode:
    """accepted: steps queued for the writer (rig thread); frames: steps it acknowledged;
    dropped: steps the full queue turned away; stop_reason: why it ended before the
    operator stopped it (stored as the `stopped_early` attr); failed: it can no longer be
    saved (the error says why); result: the saved file, once `done` is set."""

    meta: EpisodeMeta
    cameras: dict[str, CameraInfo]
    human: HumanMark | None
    started: float = field(default_factory=time.monotonic)
    writer: Writer | None = None
    accepted: int = 0
    frames: int = 0
    dropped: int = 0
    first_stamp: float | None = None
    stop_reason: str | None = None
    failed: bool = False
    result: Path | None = None
    on_done: Callable[[Episode], None] | None = None
    done: threading.Event = field(default_factory=threading.Event)


def drop(writer: Writer) -> None:
    """Discard an episode whose writes failed, without letting HDF5 hit the full disk again.

    Closing an HDF5 file flushes its metadata; on a disk that is still full that flush fails
    too, and HDF5 2.0 can then crash the whole process (seen: a segfault in H5Fclose after
    ENOSPC). Truncating the partial file first gives its space back, so the close succeeds;
    the file is deleted right after anyway.
    """
    with contextlib.suppress(OSError):
        os.truncate(writer.path, 0)
    with contextlib.suppress(*CLEANUP_ERRORS):
        writer.discard()


def describe(exc: BaseException) -> str:
    """A short reason: 'No space left on device (errno 28)' rather than HDF5's trace."""
    if isinstance(exc, WriterProcessError):
        return str(exc.strerror)
    if isinstance(exc, OSError) and exc.errno:
        return f"{os.strerror(exc.errno)} (errno {exc.errno})"
    return str(exc).splitlines()[0] if str(exc) else type(exc).__name__


def quarantine(episode: Episode, out_dir: Path, why: str) -> tuple[str, Path | None]:
    """Move the partial file of an episode whose writer was lost into `out_dir/quarantine/`
    (recovery.py, with a note); returns (what happened, for a message; where it is now)."""
    if episode.writer is None:
        return "nothing was written", None
    path = episode.writer.path
    if not path.exists():
        return f"its partial file {path.name} is gone", None
    try:
        moved = quarantine_file(path, out_dir, f"the episode writer died or was killed "
                                f"mid-episode ({why}); {episode.frames} frames were "
                                "acknowledged").moved_to
    except OSError as exc:
        return f"its partial file could not be quarantined ({exc}); it is left at {path}", None
    return f"the {episode.frames} frames written are kept in {moved}", moved
