"""Which policy checkpoints the dashboard offers: finished train jobs and run folders.

A choice is a run folder (its checkpoints/last.pt is loaded) or a .pt file; the list holds
the `train` jobs of the app's job manager that finished (`done`), newest first, then any
other run folder under the jobs folder or `runs/` that has a checkpoints/last.pt.
"""

from __future__ import annotations

from pathlib import Path

from robograsp.policies import checkpoint
from teleop_app.jobs.manager import JobManager

MAX_LISTED = 20


def finished_runs(jobs: JobManager, extra_dirs: tuple[Path, ...] = ()) -> list[Path]:
    """Run folders with a last checkpoint: done train jobs (newest first), then others."""
    found: list[Path] = []
    for job in jobs.list():
        if job.kind != "train" or job.state != "done":
            continue
        run = job.outputs.get("run_dir")
        if isinstance(run, str) and _has_checkpoint(Path(run)):
            found.append(Path(run))
    for root in (jobs.jobs_dir, *extra_dirs):
        if not Path(root).is_dir():
            continue
        last = sorted(Path(root).glob(f"**/{checkpoint.CHECKPOINT_DIR}/{checkpoint.LAST}"),
                      key=lambda p: p.stat().st_mtime, reverse=True)
        for path in last:
            run = path.parent.parent
            if run not in found:
                found.append(run)
    return found[:MAX_LISTED]


def _has_checkpoint(run: Path) -> bool:
    return (run / checkpoint.CHECKPOINT_DIR / checkpoint.LAST).is_file()
