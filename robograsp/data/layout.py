"""Where episodes live on disk: every `*.hdf5` under a folder, searched recursively, except
in the folders set aside: `trash/` (episodes removed by `robograsp dataset rm` or the
dashboard's delete, kept for a restore) and `quarantine/` (partial files a crash left
behind). Training, checking, exporting and curation all find episodes through here, so a
trashed episode never trains a policy."""

from __future__ import annotations

from pathlib import Path
from typing import Final

from robograsp.data import schema

TRASH_DIR: Final = "trash"
QUARANTINE_DIR: Final = "quarantine"
SET_ASIDE: Final = (TRASH_DIR, QUARANTINE_DIR)


def _kept(path: Path, root: Path) -> bool:
    parts = path.relative_to(root).parts[:-1]
    return path.is_file() and not any(p in SET_ASIDE or p.startswith(".") for p in parts)


def episode_files(root: str | Path) -> list[Path]:
    """Every episode file under `root` (or `root` itself if it is one), sorted."""
    root = Path(root)
    if root.is_file():
        return [root] if root.name.endswith(schema.FILE_SUFFIX) else []
    return sorted(p for p in root.rglob(f"*{schema.FILE_SUFFIX}") if _kept(p, root))


def partial_files(root: str | Path) -> list[Path]:
    """Unfinished episode files (`*.hdf5.partial`) under `root`, quarantined ones included
    (`dataset check` lists them for salvage), sorted."""
    root = Path(root)
    pattern = f"*{schema.FILE_SUFFIX}{schema.PARTIAL_SUFFIX}"
    if root.is_file():
        return [root] if root.name.endswith(schema.FILE_SUFFIX + schema.PARTIAL_SUFFIX) else []
    return sorted(p for p in root.rglob(pattern) if p.is_file())
