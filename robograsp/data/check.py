"""Episode and dataset validation: find every schema violation without modifying anything.

`check_episode` returns problem strings ("<path>: <field>: <reason>") instead of raising, so
that a dataset scan reports every bad file, not just the first. Files are untrusted: the
reader refuses oversized datasets and lying frame headers before reading or decoding them,
and the check holds one dataset in memory at a time, so a crafted file costs at most about
schema.MAX_DATASET_BYTES plus temporaries (docs/episode_format.md).
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path

import numpy as np

from robograsp.data import schema
from robograsp.data.layout import episode_files, partial_files
from robograsp.data.meta import range_problems
from robograsp.data.reader import EpisodeReader
from robograsp.errors import ConfigError, EpisodeError, RoboGraspError

# A baseline JPEG starts with SOI and ends with EOI; a cut-off frame lacks the EOI, which
# libjpeg would otherwise "decode" into a grey-padded image with only a warning.
_JPEG_SOI = b"\xff\xd8"
_JPEG_EOI = b"\xff\xd9"


def _array_problems(name: str, arr: np.ndarray, want: tuple[int | None, ...],
                    n_steps: int | None, n_classes: int) -> list[str]:
    """dtype, shape, finiteness and value-range problems of one whole per-step dataset."""
    problems: list[str] = []
    if arr.dtype != np.float64:
        problems.append(f"{name}: dtype {arr.dtype}, expected float64")
        if not np.issubdtype(arr.dtype, np.number):
            return problems
    if arr.shape != want:
        return [*problems, f"{name}: shape {arr.shape}, expected {want} (T={n_steps})"]
    if arr.size == 0:
        return problems
    finite = np.isfinite(arr).reshape(len(arr), -1).all(axis=1)
    if not finite.all():
        bad = np.flatnonzero(~finite)
        problems.append(f"{name}: non-finite values (NaN/inf) at step {int(bad[0])} "
                        f"({len(bad)} step{'s' if len(bad) != 1 else ''})")
        return problems
    problems.extend(f"{name}: {p}" for p in range_problems(name, arr, n_classes))
    if name == schema.TIMESTAMPS and len(arr) > 1:
        back = np.flatnonzero(np.diff(arr) < 0)
        if back.size:
            problems.append(f"{schema.TIMESTAMPS}: decreasing at step {int(back[0]) + 1} "
                            f"({back.size} step{'s' if back.size != 1 else ''})")
    return problems


def _check_arrays(ep: EpisodeReader, problems: list[str]) -> int | None:
    """Check STEP_ARRAYS (+ the optional ones present) one at a time, so
    that at most one dataset is in memory; returns T, or None if unknown."""
    expected = ep.meta.step_shapes()
    for name, trailing in ep.meta.step_shapes(optional=True).items():
        if ep.has(name):  # optional datasets
            expected[name] = trailing
    # T is defined by the timestamps (their length, read without their data); without
    # usable timestamps, by the first array present.
    try:
        n_steps: int | None = len(ep)
    except EpisodeError:
        n_steps = None
    order = [schema.TIMESTAMPS, *(n for n in expected if n != schema.TIMESTAMPS)]
    for name in order:
        try:
            arr = ep.array(name)
        except EpisodeError as exc:
            problems.append(exc.reason)
            continue
        if n_steps is None and arr.ndim >= 1:
            n_steps = int(arr.shape[0])
        problems.extend(_array_problems(name, arr, (n_steps, *expected[name]), n_steps,
                                        len(ep.meta.class_names)))
        del arr  # before the next one is read
    if n_steps == 0:
        problems.append("episode has no steps")
    return n_steps


def _check_camera(ep: EpisodeReader, camera: str, n_steps: int | None, decode: bool,
                  problems: list[str]) -> None:
    """Check intrinsics, extrinsics and every frame of one camera."""
    try:
        k = ep.intrinsics(camera)
        if not np.isfinite(k).all():
            problems.append(f"{schema.INTRINSICS}/{camera}: non-finite values")
    except EpisodeError as exc:
        problems.append(exc.reason)
    try:
        ext = ep.extrinsics(camera)
        if n_steps is not None and ext.shape != (n_steps, 4, 4):
            problems.append(f"{schema.EXTRINSICS}/{camera}: shape {ext.shape}, expected "
                            f"{(n_steps, 4, 4)}")
        elif not np.isfinite(ext).all():
            problems.append(f"{schema.EXTRINSICS}/{camera}: non-finite values")
    except EpisodeError as exc:
        problems.append(exc.reason)
    try:
        ep.cameras  # validates encoding/height/width attrs and intrinsics together
        n_images = ep.num_images(camera)
        if n_steps is not None and n_images != n_steps:
            problems.append(f"{schema.IMAGES}/{camera}: {n_images} frames, expected {n_steps}")
        if not decode:
            return
        # Never more frames than steps: a crafted count would only cost time.
        for t in range(n_images if n_steps is None else min(n_images, n_steps)):
            buf = ep.encoded_image(camera, t)
            raw = buf.tobytes()
            if not (raw.startswith(_JPEG_SOI) and raw.endswith(_JPEG_EOI)):
                problems.append(f"{schema.IMAGES}/{camera}: frame {t} is not a complete JPEG")
                return  # one bad frame usually means many; don't flood the report
            ep.decode(camera, buf, t)
    except EpisodeError as exc:
        problems.append(exc.reason)
    except (OSError, ValueError) as exc:
        problems.append(f"{schema.IMAGES}/{camera}: unreadable: {exc}")


def check_episode(path: str | Path, *, decode_images: bool = True) -> list[str]:
    """All schema problems of one episode file; an empty list means it is valid.

    Checks the root attrs, every STEP_ARRAYS dataset (length T, trailing shape, float64,
    finite), value ranges (grasp boxes, gripper in [0, 1], unit ee_pose quaternions,
    non-decreasing timestamps) and every camera (intrinsics, (T, 4, 4) extrinsics, T frames
    that decode to the recorded size). `decode_images=False` skips the decoding, which is
    most of the cost. Never raises for a bad file; each problem reads "<path>: <reason>".
    """
    path = Path(path)
    problems: list[str] = []
    try:
        with EpisodeReader(path) as ep:
            try:
                datetime.fromisoformat(ep.meta.created)
            except ValueError:
                problems.append(f"attribute created is not ISO-8601: {ep.meta.created!r}")
            n_steps = _check_arrays(ep, problems)
            for camera in ep.camera_names:
                _check_camera(ep, camera, n_steps, decode_images, problems)
    except EpisodeError as exc:
        problems.append(exc.reason)
    except RoboGraspError as exc:  # any other refusal (a frame, a config) is a problem too
        problems.append(str(exc))
    except (OSError, ValueError, KeyError, TypeError) as exc:
        # h5py raises these for damage deep inside an otherwise openable file.
        problems.append(f"unreadable: {type(exc).__name__}: {exc}")
    except MemoryError:  # the reader's limits should prevent it; a scan must still go on
        problems.append("unreadable: needs more memory than is available")
    # A shared cause (e.g. a broken camera attr) can surface once per camera; report it once.
    return [str(EpisodeError(path, p)) for p in dict.fromkeys(problems)]


@dataclass
class DatasetReport:
    """Result of `check_dataset`: which episode files are valid, which are not and why."""

    root: Path
    good: list[Path] = field(default_factory=list)
    bad: dict[Path, list[str]] = field(default_factory=dict)
    partial: list[Path] = field(default_factory=list)  # incomplete, not counted

    @property
    def ok(self) -> bool:
        """True when no complete episode file has problems (partial files don't count)."""
        return not self.bad

    def to_json(self) -> dict[str, object]:
        """A JSON-serialisable summary (paths as strings)."""
        return {
            "root": str(self.root),
            "ok": self.ok,
            "episodes": len(self.good) + len(self.bad),
            "good": [str(p) for p in self.good],
            "bad": {str(p): probs for p, probs in self.bad.items()},
            "partial": [str(p) for p in self.partial],
        }


def _scan(root: Path) -> tuple[list[Path], list[Path]]:
    """(episode files, partial files) under root, sorted; root may be a single file."""
    root = Path(root)
    if root.is_file():
        is_partial = root.name.endswith(schema.FILE_SUFFIX + schema.PARTIAL_SUFFIX)
        return ([], [root]) if is_partial else ([root], [])
    if not root.is_dir():
        raise ConfigError(f"dataset root {str(root)!r} does not exist")
    return episode_files(root), partial_files(root)  # trash/ and quarantine/ set aside


def check_dataset(root: str | Path, *, decode_images: bool = True) -> DatasetReport:
    """Check every `*.hdf5` under `root` (recursively); `*.partial` files are only listed.

    Raises ConfigError if `root` does not exist; never for a bad episode file.
    """
    episodes, partial = _scan(Path(root))
    report = DatasetReport(root=Path(root), partial=partial)
    for path in episodes:
        problems = check_episode(path, decode_images=decode_images)
        if problems:
            report.bad[path] = problems
        else:
            report.good.append(path)
    return report


def dataset_info(root: str | Path) -> dict[str, object]:
    """Summary statistics over the readable episodes under `root` (metadata only, fast).

    Returns a JSON-serialisable dict: episodes, frames (total steps), tasks / targets /
    sources / robots -> episode count, success_rate (None without episodes), duration_s
    (total nominal duration, steps / fps [s]), unreadable (files that failed to open or
    lack timestamps), partial (count of incomplete recordings). Run `check_dataset` for
    validity; this only reads attrs and lengths.
    """
    episodes, partial = _scan(Path(root))
    tasks: Counter[str] = Counter()
    targets: Counter[str] = Counter()
    sources: Counter[str] = Counter()
    robots: Counter[str] = Counter()
    frames = successes = 0
    duration = 0.0
    unreadable: list[str] = []
    for path in episodes:
        try:
            with EpisodeReader(path) as ep:
                n_steps = len(ep)
                meta = ep.meta
        except (EpisodeError, OSError, ValueError) as exc:
            unreadable.append(str(exc) if isinstance(exc, EpisodeError) else f"{path}: {exc}")
            continue
        tasks[meta.task] += 1
        targets[meta.target] += 1
        sources[meta.source] += 1
        robots[meta.robot] += 1
        successes += meta.success
        frames += n_steps
        duration += n_steps / meta.fps
    n_episodes = sum(tasks.values())
    return {
        "episodes": n_episodes,
        "frames": frames,
        "tasks": dict(sorted(tasks.items())),
        "targets": dict(sorted(targets.items())),
        "sources": dict(sorted(sources.items())),
        "robots": dict(sorted(robots.items())),
        "success_rate": successes / n_episodes if n_episodes else None,
        "duration_s": duration,
        "unreadable": unreadable,
        "partial": len(partial),
    }
