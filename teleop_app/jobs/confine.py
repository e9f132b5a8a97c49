"""Where a job may read and write: inside the app's data roots, nowhere else.

The roots are the recordings folder (`--out`), the jobs folder (`--jobs-dir`) and the
folders named with `teleop-app --data-root DIR`. Every path a job is given is resolved
(relative to the job's working folder, symlinks followed, `..` collapsed) and must land
inside one of them; folders it reads are also searched for symlinks that lead out. On
top of that, what a job writes must not destroy what it did not make:

- an output folder is a new folder strictly inside a root (never a root itself), and holds
  no episodes (`*.hdf5`) and no symlinks;
- an output file (`eval --out`) is a new `.json` file: nothing existing is overwritten;
- `reproduce --out` deletes and re-collects the episodes under `OUT/episodes/` when a stage
  is missing, so it must be a new folder or an earlier reproduce run (`OUT/stages/`),
  outside the recordings folder.

Checks run when the job is submitted; a folder an operator changes by hand afterwards is
not watched (docs/jobs.md, "Where a job may read and write").
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import yaml

from teleop_app.jobs.errors import JobPathError

EPISODE_SUFFIXES = (".hdf5", ".hdf5.partial")
MAX_SCANNED = 200_000  # entries walked per folder before giving up (fail closed)


@dataclass(frozen=True)
class DataRoots:
    """The folders jobs may touch (resolved). recordings: the app's `--out` (None for a
    manager without one); jobs: the jobs folder; extra: `--data-root` folders."""

    jobs: Path
    recordings: Path | None = None
    extra: tuple[Path, ...] = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "jobs", Path(self.jobs).resolve())
        if self.recordings is not None:
            object.__setattr__(self, "recordings", Path(self.recordings).resolve())
        object.__setattr__(self, "extra", tuple(Path(p).resolve() for p in self.extra))

    @property
    def all(self) -> tuple[Path, ...]:
        rec = (self.recordings,) if self.recordings is not None else ()
        return (*rec, self.jobs, *self.extra)

    def describe(self) -> str:
        parts = [f"recordings {self.recordings}"] if self.recordings is not None else []
        parts.append(f"jobs {self.jobs}")
        parts += [f"--data-root {p}" for p in self.extra]
        return ", ".join(parts)

    def contains(self, path: Path) -> bool:
        return any(_within(path, root) for root in self.all)


def _within(path: Path, root: Path) -> bool:
    return path == root or root in path.parents


class PathRules:
    """The checks for one job: `name` is how errors call the argument ("eval --out")."""

    def __init__(self, roots: DataRoots, cwd: Path) -> None:
        self.roots = roots
        self.cwd = cwd

    def resolve(self, name: str, value: Path) -> Path:
        """`value` made absolute against the job's cwd and resolved; must be in a root."""
        path = (value if value.is_absolute() else self.cwd / value).resolve()
        if not self.roots.contains(path):
            raise JobPathError(
                f"{name}: {path} is outside the app's data roots ({self.roots.describe()}); "
                "give a path inside one of them, or start teleop-app with --data-root DIR")
        return path

    # --- roles ------------------------------------------------------------------------
    def read(self, name: str, value: Path) -> Path:
        """Something the job reads: a file, or a folder with no symlink leading out."""
        path = self.resolve(name, value)
        if path.is_dir():
            for entry in _walk(name, path):
                if entry.is_symlink():
                    self.resolve(f"{name} (symlink {entry})", entry)
        return path

    def episodes(self, name: str, value: Path) -> Path:
        """Episodes a job reads and rewrites in place (`detector label DIR`); a root
        itself is fine (labelling the recordings folder is the point)."""
        return self.read(name, value)

    def dataset(self, name: str, value: Path) -> Path:
        """A YOLO data.yaml (or its folder) and the image folders it names."""
        path = self.read(name, value)
        spec_file = path / "data.yaml" if path.is_dir() else path
        if not spec_file.is_file():
            return path  # the command reports the missing file itself
        try:
            spec = yaml.safe_load(spec_file.read_text()) or {}
        except (OSError, yaml.YAMLError) as exc:
            raise JobPathError(f"{name}: {spec_file} is not readable YAML: {exc}") from None
        if not isinstance(spec, dict):
            raise JobPathError(f"{name}: {spec_file} is not a dataset YAML (a mapping)")
        root = Path(str(spec.get("path") or spec_file.parent))
        root = self.read(f"{name} ({spec_file.name} path:)", root)
        for split in ("train", "val", "test", "minival"):
            entries = spec.get(split)
            for entry in entries if isinstance(entries, list) else [entries]:
                if entry:
                    self.read(f"{name} ({spec_file.name} {split}:)", root / str(entry))
        return path

    def out_dir(self, name: str, value: Path, own_episodes: Path | None = None) -> Path:
        """A folder the job creates or fills. own_episodes: a subfolder whose episodes are
        the job's own from an earlier run (reproduce), not refused."""
        path = self.resolve(name, value)
        if path in self.roots.all:
            raise JobPathError(f"{name}: {path} is a data root itself; jobs write into a new "
                               "folder inside a root, e.g. " + str(path / "my_run"))
        if path.exists() and not path.is_dir():
            raise JobPathError(f"{name}: {path} exists and is not a folder")
        if path.is_dir():
            for entry in _walk(name, path):
                if entry.is_symlink():
                    raise JobPathError(f"{name}: {path} holds a symlink ({entry}); jobs "
                                       "write only into plain folders")
                if (entry.name.endswith(EPISODE_SUFFIXES)
                        and not (own_episodes and _within(entry, own_episodes))):
                    raise JobPathError(f"{name}: {path} holds episodes ({entry}); a job "
                                       "never writes over episodes: choose a new folder")
        return path

    def out_file(self, name: str, value: Path, suffix: str = ".json") -> Path:
        """A new file the job writes: never an existing one (episodes, another job's
        report, anything), and only with `suffix`."""
        raw = value if value.is_absolute() else self.cwd / value
        if os.path.lexists(raw):
            raise JobPathError(f"{name}: {raw} already exists; a job writes only new "
                               "files, choose another name")
        path = self.resolve(name, value)
        if path.suffix != suffix:
            raise JobPathError(f"{name}: {path} must be a {suffix} file")
        if path.exists():  # the name was a symlink to an existing file
            raise JobPathError(f"{name}: {path} already exists; a job writes only new files")
        return path

    def reproduce_out(self, name: str, value: Path) -> Path:
        """`reproduce --out`: it deletes episodes under OUT/episodes/ when a stage is
        missing, so only a new folder or an earlier reproduce run (OUT/stages/) will do,
        and never inside or around the recordings folder."""
        path = self.resolve(name, value)
        rec = self.roots.recordings
        if rec is not None and (_within(path, rec) or _within(rec, path)):
            raise JobPathError(f"{name}: {path} overlaps the recordings folder ({rec}); "
                               "reproduce collects and deletes its own episodes, so give "
                               "it a folder of its own, e.g. " + str(self.roots.jobs / "repro"))
        earlier_run = (path / "stages").is_dir()
        return self.out_dir(name, value, own_episodes=path / "episodes" if earlier_run
                            else None)


def _walk(name: str, root: Path) -> Iterator[Path]:
    """Every entry under `root` (symlinks listed, never followed); fails closed past
    MAX_SCANNED entries."""
    count = 0
    for folder, dirs, files in os.walk(root, followlinks=False):
        for entry in (*dirs, *files):
            count += 1
            if count > MAX_SCANNED:
                raise JobPathError(f"{name}: {root} holds more than {MAX_SCANNED} entries; "
                                   "too many to check, give a smaller folder")
            yield Path(folder) / entry
