"""Curation without loss: `robograsp dataset rm | mv | merge | split | relabel`.

Every operation is planned in full before anything moves (each selected file opened and
its metadata read; a clash or an unreadable file stops it with the file named), and each
step leaves every episode whole in at least one place, so a kill at any moment loses
nothing and running the same command again finishes the job:

- rm moves episodes into `<dir>/trash/` (set aside from training, checking and export:
  robograsp/data/layout.py); `mv <dir>/trash <dir> --file NAME` restores one.
- mv never overwrites: on one filesystem a hard link under the new name, then the old name
  unlinked (a kill in between leaves both names of one file, which the next run finishes);
  across filesystems a copy beside the destination, synced, linked into place, then the
  source removed.
- merge and split build their output beside it (`.OUT.curate-partial`) from hard links
  (copies across filesystems) and publish it with one rename; the sources are never
  touched. A name that two sources share is refused, never renamed or overwritten.
- relabel writes the new outcome into a synced copy and renames it over the original.
"""

from __future__ import annotations

import errno
import os
import random
import secrets
import shutil
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path

import h5py

from robograsp.data import schema
from robograsp.data.layout import TRASH_DIR, episode_files
from robograsp.data.reader import EpisodeReader
from robograsp.errors import ConfigError, EpisodeError

OUTCOMES = ("success", "failure")
SPLIT_KEYS = ("outcome", "target", "task", "date")
TMP_MARK = ".curate-tmp"  # a copy on its way in; never an episode name (no .hdf5 end)
PARTIAL_DIR = ".curate-partial"


@dataclass(frozen=True)
class Selection:
    """Which episodes: all given criteria must hold. files: names or paths of episodes;
    outcome: success / failure; since / until: the episode's `created` time (inclusive
    dates, UTC)."""

    files: tuple[str, ...] = ()
    outcome: str | None = None
    target: str | None = None
    task: str | None = None
    since: datetime | None = None
    until: datetime | None = None
    everything: bool = False

    def __post_init__(self) -> None:
        if self.outcome is not None and self.outcome not in OUTCOMES:
            raise ConfigError(f"--outcome {self.outcome!r}: choose success or failure")
        if self.empty and not self.everything:
            raise ConfigError("select episodes with --file, --outcome, --target, --task, "
                              "--since or --until (or --all for every episode)")

    @property
    def empty(self) -> bool:
        return not (self.files or self.outcome or self.target or self.task or self.since
                    or self.until)

    def matches(self, path: Path, info: _Info) -> bool:
        if self.files and not any(_names_file(f, path) for f in self.files):
            return False
        if self.outcome is not None and info.success != (self.outcome == "success"):
            return False
        if self.target is not None and info.target != self.target:
            return False
        if self.task is not None and info.task != self.task:
            return False
        if self.since is not None and info.created < self.since:
            return False
        return not (self.until is not None and info.created > self.until)


@dataclass(frozen=True)
class _Info:
    task: str
    target: str
    success: bool
    created: datetime


@dataclass
class Result:
    """What an operation did: (from, to) per episode; `skipped` those already done by an
    earlier, interrupted run."""

    moved: list[tuple[Path, Path]] = field(default_factory=list)
    skipped: list[Path] = field(default_factory=list)
    out: Path | None = None

    def to_json(self) -> dict[str, object]:
        return {"moved": [[str(a), str(b)] for a, b in self.moved],
                "skipped": [str(p) for p in self.skipped],
                "out": str(self.out) if self.out is not None else None}


def parse_date(text: str, *, end: bool = False) -> datetime:
    """YYYY-MM-DD (the whole day: its start, or its end with end=True) or an ISO time."""
    try:
        when = datetime.fromisoformat(text)
    except ValueError as exc:
        raise ConfigError(f"date {text!r}: use YYYY-MM-DD or an ISO-8601 time") from exc
    if len(text) == 10 and end:
        when = when.replace(hour=23, minute=59, second=59, microsecond=999999)
    return when if when.tzinfo else when.replace(tzinfo=timezone.utc)


def _names_file(given: str, path: Path) -> bool:
    g = Path(given)
    if g.is_absolute() or len(g.parts) > 1:
        try:
            return g.resolve() == path.resolve()
        except OSError:
            return False
    return path.name == given


def _info(path: Path) -> _Info:
    try:
        with EpisodeReader(path) as reader:
            meta = reader.meta
            created = datetime.fromisoformat(meta.created)
    except ValueError as exc:
        raise EpisodeError(f"{path}: 'created' is not an ISO-8601 time ({exc})") from exc
    if created.tzinfo is None:
        created = created.replace(tzinfo=timezone.utc)
    return _Info(meta.task, meta.target, bool(meta.success), created)


def select(root: Path, selection: Selection) -> list[Path]:
    """The episodes under `root` that the selection picks. Every candidate (all of them,
    or those named by --file) is read first: an unreadable one is an EpisodeError naming it
    (nothing has moved yet). A --file that names no episode here is a ConfigError."""
    root = Path(root)
    if not root.is_dir():
        raise ConfigError(f"{str(root)!r} is not a folder of episodes")
    paths = episode_files(root)
    # Named files first: only episodes the names leave in the running are opened.
    named = [p for p in paths if not selection.files
             or any(_names_file(f, p) for f in selection.files)]
    picked = [p for p in named if selection.matches(p, _info(p))]
    for given in selection.files:
        if not any(_names_file(given, p) for p in paths):
            raise ConfigError(f"--file {given!r}: no such episode under {str(root)!r}")
    return picked


# --- moving files without loss ------------------------------------------------------------
def _fsync_dir(folder: Path) -> None:
    fd = os.open(folder, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _copy_synced(src: Path, dst: Path) -> None:
    with open(src, "rb") as fin, open(dst, "xb") as fout:
        shutil.copyfileobj(fin, fout, 1 << 20)
        fout.flush()
        os.fsync(fout.fileno())
    shutil.copystat(src, dst)


def _link_or_copy(src: Path, dst: Path) -> None:
    """dst becomes a second name of src (or, across filesystems, a synced copy put in
    place with a link); never overwrites: FileExistsError if dst exists."""
    try:
        os.link(src, dst)
        return
    except OSError as exc:
        if exc.errno not in (errno.EXDEV, errno.EPERM, errno.ENOTSUP):
            raise
    tmp = dst.with_name(f"{dst.name}.{secrets.token_hex(3)}{TMP_MARK}")
    try:
        _copy_synced(src, tmp)
        os.link(tmp, dst)
    finally:
        tmp.unlink(missing_ok=True)


def move_file(src: Path, dst: Path) -> bool:
    """Move one episode, never overwriting. True if it moved; False if an interrupted
    earlier run had already put it there (then the leftover source name is removed)."""
    if os.path.abspath(src) == os.path.abspath(dst):
        raise ConfigError(f"{src} would move onto itself: nothing moved")
    if dst.exists():
        if src.exists() and os.path.samefile(src, dst):
            src.unlink()  # the link was made, the unlink was not: finish
            return False
        raise ConfigError(f"{dst} exists already: not overwritten")
    dst.parent.mkdir(parents=True, exist_ok=True)
    _link_or_copy(src, dst)
    _fsync_dir(dst.parent)
    src.unlink()
    _fsync_dir(src.parent)
    return True


def _clean_stale_tmp(folder: Path) -> None:
    if folder.is_dir():
        for tmp in folder.glob(f"*{TMP_MARK}"):
            tmp.unlink(missing_ok=True)


# --- operations ---------------------------------------------------------------------------
def _trash_name(trash: Path, src: Path) -> Path:
    """src's name in the trash; the same file there already (an interrupted run) keeps
    it, another file of that name gets a suffix on the new one: both kept."""
    candidate = trash / src.name
    if candidate.exists() and os.path.samefile(candidate, src):
        return candidate
    stem = src.name[: -len(schema.FILE_SUFFIX)]
    while candidate.exists():
        candidate = trash / f"{stem}_{secrets.token_hex(3)}{schema.FILE_SUFFIX}"
    return candidate


def remove(root: Path, selection: Selection,
           progress: Callable[[Path], None] | None = None) -> Result:
    """Move the selected episodes into `root/trash/` (a name already in the trash gets a
    suffix: both kept)."""
    root = Path(root)
    picked = select(root, selection)
    trash = root / TRASH_DIR
    _clean_stale_tmp(trash)
    result = Result(out=trash)
    for src in picked:
        dst = _trash_name(trash, src)
        move_file(src, dst)
        result.moved.append((src, dst))
        if progress is not None:
            progress(src)
    return result


def move(src_root: Path, dst_root: Path, selection: Selection,
         progress: Callable[[Path], None] | None = None) -> Result:
    """Move the selected episodes into `dst_root` (flat: their names, no sub-folders).
    A name already in `dst_root` is refused before anything moves, unless it is the same
    file (an interrupted earlier run), which is finished."""
    src_root, dst_root = Path(src_root), Path(dst_root)
    if dst_root.exists() and src_root.exists() and os.path.samefile(src_root, dst_root):
        raise ConfigError(f"mv: {str(src_root)!r} and {str(dst_root)!r} are the same folder")
    picked = select(src_root, selection)
    names: dict[str, Path] = {}
    for p in picked:
        if p.name in names:
            raise ConfigError(f"two selected episodes are both named {p.name}: "
                              f"{names[p.name]} and {p}")
        names[p.name] = p
    clashes = [dst_root / p.name for p in picked if (dst_root / p.name).exists()
               and not os.path.samefile(p, dst_root / p.name)]
    if clashes:
        raise ConfigError(f"{len(clashes)} episode name(s) exist in {str(dst_root)!r} "
                          f"already (first: {clashes[0].name}): nothing moved")
    dst_root.mkdir(parents=True, exist_ok=True)
    _clean_stale_tmp(dst_root)
    result = Result(out=dst_root)
    for src in picked:
        dst = dst_root / src.name
        if move_file(src, dst):
            result.moved.append((src, dst))
        else:
            result.skipped.append(src)
        if progress is not None:
            progress(src)
    return result


def _publish_tree(out: Path, plan: Sequence[tuple[Path, Path]],
                  progress: Callable[[Path], None] | None) -> None:
    """Build `out` from (source, relative destination) pairs beside it, then rename it
    into place in one step. A leftover from an interrupted run is replaced."""
    if out.exists():
        raise ConfigError(f"--out {str(out)!r} exists already: give a new folder")
    out.parent.mkdir(parents=True, exist_ok=True)
    partial = out.with_name(f".{out.name}{PARTIAL_DIR}")
    if partial.exists():
        shutil.rmtree(partial)  # an interrupted build: links and copies only, no sources
    partial.mkdir()
    for src, rel in plan:
        dst = partial / rel
        dst.parent.mkdir(parents=True, exist_ok=True)
        _link_or_copy(src, dst)
        if progress is not None:
            progress(src)
    for folder in {partial / rel.parent for _, rel in plan} | {partial}:
        _fsync_dir(folder)
    os.rename(partial, out)
    _fsync_dir(out.parent)


def merge(sources: Sequence[Path], out: Path,
          progress: Callable[[Path], None] | None = None) -> Result:
    """One new folder `out` with every episode of `sources` (flat). Two episodes with one
    name are refused, naming both."""
    if not sources:
        raise ConfigError("merge: give at least one source folder")
    by_name: dict[str, Path] = {}
    for root in sources:
        root = Path(root)
        if not root.is_dir():
            raise ConfigError(f"merge: {str(root)!r} is not a folder of episodes")
        for p in episode_files(root):
            _info(p)  # unreadable: named now, before anything is built
            if p.name in by_name:
                raise ConfigError(f"merge: {p.name} is in two sources ({by_name[p.name]} and "
                                  f"{p}): rename or remove one first; nothing merged")
            by_name[p.name] = p
    if not by_name:
        raise ConfigError("merge: the sources hold no episodes")
    plan = [(p, Path(name)) for name, p in sorted(by_name.items())]
    _publish_tree(Path(out), plan, progress)
    return Result(moved=[(p, Path(out) / rel) for p, rel in plan], out=Path(out))


def split(root: Path, out: Path, by: str | None = None, fraction: float | None = None,
          seed: int = 0, progress: Callable[[Path], None] | None = None) -> Result:
    """A new folder `out` with one sub-folder per group of `root`'s episodes: by outcome
    (success/, failure/), target, task or date (YYYY-MM-DD of `created`), or, with
    `fraction`, train/ and val/ (that fraction of episodes, seeded, in val/). The
    episodes stay where they are; `out` holds links (copies across filesystems)."""
    if (by is None) == (fraction is None):
        raise ConfigError("split: give --by outcome|target|task|date or --fraction F")
    if by is not None and by not in SPLIT_KEYS:
        raise ConfigError(f"split --by {by!r}: choose from {', '.join(SPLIT_KEYS)}")
    if fraction is not None and not 0.0 < fraction < 1.0:
        raise ConfigError(f"split --fraction must be in (0, 1), got {fraction}")
    paths = episode_files(Path(root))
    if not paths:
        raise ConfigError(f"split: no episodes under {str(root)!r}")
    infos = {p: _info(p) for p in paths}
    names = [p.name for p in paths]
    if len(set(names)) != len(names):
        dup = next(n for n in names if names.count(n) > 1)
        raise ConfigError(f"split: two episodes are named {dup} under {str(root)!r}")
    groups: dict[Path, str] = {}
    if fraction is not None:
        order = list(paths)
        random.Random(seed).shuffle(order)
        n_val = max(1, round(fraction * len(order))) if len(order) > 1 else 0
        for i, p in enumerate(order):
            groups[p] = "val" if i < n_val else "train"
    else:
        for p, info in infos.items():
            groups[p] = {"outcome": "success" if info.success else "failure",
                         "target": info.target, "task": info.task,
                         "date": info.created.date().isoformat()}[by]  # type: ignore[index]
    plan = [(p, Path(_safe_part(groups[p])) / p.name) for p in paths]
    _publish_tree(Path(out), plan, progress)
    return Result(moved=[(p, Path(out) / rel) for p, rel in plan], out=Path(out))


def _safe_part(name: str) -> str:
    """A group name as one folder name (target names come from files)."""
    cleaned = "".join(c if c.isalnum() or c in "-_." else "_" for c in name).strip(".")
    return cleaned or "_"


def relabel(path: Path, outcome: str) -> bool:
    """Set an episode's outcome (`success` attr). Written into a synced copy renamed over
    the original: a kill leaves the old file or the new one, never half of either.
    Returns False if it already had that outcome (nothing written)."""
    if outcome not in OUTCOMES:
        raise ConfigError(f"relabel: outcome {outcome!r}: choose success or failure")
    path = Path(path)
    info = _info(path)  # an EpisodeError naming it if it is not a readable episode
    success = outcome == "success"
    if info.success == success:
        return False
    _clean_stale_tmp(path.parent)
    tmp = path.with_name(f"{path.name}.{secrets.token_hex(3)}{TMP_MARK}")
    try:
        _copy_synced(path, tmp)
        with h5py.File(tmp, "r+") as f:
            f.attrs["success"] = success
        with open(tmp, "rb+") as f:
            os.fsync(f.fileno())
        os.replace(tmp, path)
        _fsync_dir(path.parent)
    finally:
        tmp.unlink(missing_ok=True)
    return True

