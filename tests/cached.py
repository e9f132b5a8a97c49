"""Fixtures worth training once: built into the pytest cache under a key of what they are
built from, so a developer's later runs reuse them until that changes, and a fresh clone
(CI) builds them once."""

from __future__ import annotations

import fcntl
import hashlib
import json
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest


def code_digest(root: Path, parts: tuple[str, ...]) -> str:
    """A hash of the Python source under `parts` (folders or files, relative to root)."""
    h = hashlib.sha256()
    for part in parts:
        path = root / part
        for f in sorted(path.rglob("*.py") if path.is_dir() else [path]):
            if f.is_file():
                h.update(f.relative_to(root).as_posix().encode())
                h.update(f.read_bytes())
    return h.hexdigest()[:16]


def cached_build(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory,
                 name: str, spec: Any, code: tuple[str, ...],
                 build: Callable[[Path], dict[str, Any]]) -> tuple[Path, dict[str, Any]]:
    """Run `build(folder)` once for this `spec` (JSON-able) and this source, keep what it
    returns (JSON-able) beside what it wrote, and return (folder, that record).

    The key covers the spec, the versions of torch and Ultralytics (their training changes
    with them) and a hash of the source under `code`; a changed line there rebuilds. A file
    lock makes the second xdist worker wait for the first one's build instead of repeating
    it. Without a cache (`-p no:cacheprovider`) it builds into a temporary folder."""
    import torch
    import ultralytics

    root = Path(request.config.rootpath)
    key = hashlib.sha256(json.dumps([spec, torch.__version__, ultralytics.__version__,
                                     code_digest(root, code)]).encode()).hexdigest()[:16]
    folder = (Path(request.config.cache.mkdir(f"{name}-{key}"))
              if getattr(request.config, "cache", None) is not None
              else tmp_path_factory.mktemp(name))
    done = folder / "result.json"
    with (folder / ".lock").open("w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)  # held until the other worker's build is saved
        if not done.is_file():
            # What a killed build left behind goes first: collecting into a half-filled
            # episode folder would train on more episodes than the spec says.
            for child in folder.iterdir():
                if child.name != ".lock":
                    shutil.rmtree(child) if child.is_dir() else child.unlink()
            record = build(folder)
            tmp = done.with_suffix(".tmp")
            tmp.write_text(json.dumps(record))
            tmp.replace(done)  # a build killed half-way leaves no result.json: it reruns
            _prune(folder, name)
    return folder, json.loads(done.read_text())


def _prune(keep: Path, name: str) -> None:
    """Remove the builds of `name` under other keys (older code or spec: tens of MB each,
    one more per change to the code they depend on), except one whose lock is held (a
    build running in another session of this checkout)."""
    for other in keep.parent.glob(f"{name}-*"):
        if other == keep or not other.is_dir():
            continue
        with (other / ".lock").open("w") as lock:
            try:
                fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                continue
            shutil.rmtree(other, ignore_errors=True)
