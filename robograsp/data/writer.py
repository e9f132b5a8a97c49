"""EpisodeWriter: records one episode into an HDF5 file laid out per `schema`.

The file is written under a `.partial` name and only published under its final name by
`save()`, after it has been closed and fsync'ed, so a crash or a discarded episode never
leaves something that looks like a complete episode, and an existing file is never replaced.
"""

from __future__ import annotations

import contextlib
import enum
import errno
import json
import os
import re
import secrets
from collections.abc import Mapping
from datetime import datetime, timezone
from pathlib import Path
from types import TracebackType

import cv2
import h5py
import numpy as np

from robograsp.data import schema
from robograsp.data.meta import (
    AttrValue,
    CameraInfo,
    EpisodeMeta,
    clean_extra_attrs,
    range_problems,
)
from robograsp.errors import ConfigError, EpisodeError

# Rows per chunk for the small per-step arrays: a few KiB per chunk, so appending one step
# does not rewrite a large chunk and a short episode does not waste much space.
ARRAY_CHUNK_STEPS = 64
_CREATE_TRIES = 16
_TASK_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]*")
# os.link errors meaning "this filesystem has no hard links" (not "name taken").
_NO_LINK_ERRNOS = frozenset({errno.EPERM, errno.ENOTSUP, errno.EOPNOTSUPP, errno.EXDEV,
                             errno.EMLINK, errno.ENOSYS})


class _State(enum.Enum):
    OPEN = "open"
    BROKEN = "broken"  # a write failed mid-step; datasets may disagree in length
    CLOSED = "closed"  # closed by save() but not published (publishing failed)
    SAVED = "saved"
    DISCARDED = "discarded"


def _fsync_dir(directory: Path) -> None:
    """Make a directory entry change (create / link / unlink) durable, where supported."""
    with contextlib.suppress(OSError):  # e.g. Windows cannot open (or fsync) a directory
        fd = os.open(directory, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def _publish(partial: Path, final: Path) -> Path:
    """Give `partial` a final name without ever replacing an existing file; returns it.

    A hard link is atomic and fails if the name exists. Filesystems without hard links get
    an exclusively created placeholder that the (complete) file then replaces: the name is
    ours from the moment it exists.
    """
    candidate = final
    for _ in range(_CREATE_TRIES):
        try:
            try:
                os.link(partial, candidate)
            except OSError as exc:
                if isinstance(exc, FileExistsError) or exc.errno not in _NO_LINK_ERRNOS:
                    raise
                os.close(os.open(candidate, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644))
                os.replace(partial, candidate)
                return candidate
        except FileExistsError:
            candidate = final.with_name(f"{final.stem}_{secrets.token_hex(3)}{final.suffix}")
            continue
        os.unlink(partial)
        return candidate
    raise FileExistsError(errno.EEXIST, "no free episode file name", str(final))


class EpisodeWriter:
    """Writes one episode step by step; publish it with `save()` or drop it with `discard()`.

    Used as a context manager, leaving the block with an exception, or without having called
    `save()`, discards the episode.
    """

    def __init__(self, out_dir: Path, meta: EpisodeMeta, cameras: Mapping[str, CameraInfo],
                 predictions: bool = False, human_marks: bool = False,
                 obbs: bool = False, obb_predictions: bool = False) -> None:
        """Create `out_dir/<task>_<YYYYmmddTHHMMSS>_<hex6>.hdf5.partial` (never overwriting).

        Args:
            out_dir: directory for the episode; created if missing.
            meta: the episode metadata.
            cameras: camera name -> CameraInfo; keys must equal the infos' names.
            predictions: also record a live detector's box per step
                (/observations/grasp_box_pred; `add_step(grasp_box_pred=...)` then required).
            human_marks: also record per step whether the operator had taken over from a
                policy (/action_human; `add_step(human=...)` then required).
            obbs: also record oriented grasp boxes (/observations/grasp_obb and
                object_obbs; `add_step(grasp_obb=..., object_obbs=...)` then required).
            obb_predictions: also record an oriented live detector's rotated box per step
                (/observations/grasp_obb_pred, with predictions=True;
                `add_step(grasp_obb_pred=...)` then required).
        """
        if obb_predictions and not predictions:
            raise ConfigError("obb_predictions needs predictions: the rotated box is recorded "
                              "beside the axis-aligned one")
        if not _TASK_NAME.fullmatch(meta.task):
            raise ConfigError(f"task {meta.task!r} cannot be used in a file name; use "
                              "letters, digits, '_', '.', '-'")
        for key, cam in cameras.items():
            if key != cam.name:
                raise ConfigError(f"cameras[{key!r}] describes a camera named {cam.name!r}")
        self._meta = meta
        self._cameras = dict(cameras)
        self._predictions = predictions
        self._human_marks = human_marks
        self._obbs = obbs
        self._obb_predictions = obb_predictions
        self._n_steps = 0
        self._last_timestamp = -np.inf
        out_dir = Path(out_dir)
        out_dir.mkdir(parents=True, exist_ok=True)
        start = datetime.now(timezone.utc)
        stamp = start.strftime("%Y%m%dT%H%M%S")
        for _ in range(_CREATE_TRIES):
            name = f"{meta.task}_{stamp}_{secrets.token_hex(3)}{schema.FILE_SUFFIX}"
            if (out_dir / name).exists():
                continue  # the final name is taken; don't even start towards it
            path = out_dir / f"{name}{schema.PARTIAL_SUFFIX}"
            try:
                # "x" = exclusive create: fails instead of truncating a concurrent writer's file.
                self._file = h5py.File(path, "x")
            except FileExistsError:
                continue
            break
        else:
            raise EpisodeError(out_dir, "could not find a free episode file name")
        self._path = path
        self._state = _State.OPEN
        try:
            self._create_layout(start)
        except BaseException:
            self.discard()
            raise

    def _create_layout(self, start: datetime) -> None:
        f = self._file
        f.attrs.update(self._meta.root_attrs())
        f.attrs["format"] = schema.FORMAT
        f.attrs["version"] = schema.VERSION
        f.attrs["success"] = False  # until save(); keeps a crashed partial file readable
        f.attrs["created"] = start.isoformat(timespec="milliseconds")
        f.attrs["cameras"] = json.dumps(list(self._cameras))
        for cam in self._cameras.values():
            # One JPEG per chunk: reading frame t touches exactly one chunk.
            ds = f.create_dataset(f"{schema.IMAGES}/{cam.name}", shape=(0,), maxshape=(None,),
                                  dtype=h5py.vlen_dtype(np.uint8), chunks=(1,))
            ds.attrs["encoding"] = schema.IMAGE_ENCODING
            ds.attrs["height"] = cam.height
            ds.attrs["width"] = cam.width
            f.create_dataset(f"{schema.INTRINSICS}/{cam.name}", data=cam.intrinsics)
            f.create_dataset(f"{schema.EXTRINSICS}/{cam.name}", shape=(0, 4, 4),
                             maxshape=(None, 4, 4), dtype=np.float64,
                             chunks=(ARRAY_CHUNK_STEPS, 4, 4))
        for name, trailing in self._step_shapes().items():
            f.create_dataset(name, shape=(0, *trailing), maxshape=(None, *trailing),
                             dtype=np.float64, chunks=(ARRAY_CHUNK_STEPS, *trailing))

    def _step_shapes(self) -> dict[str, tuple[int, ...]]:
        shapes = self._meta.step_shapes()
        optional = self._meta.step_shapes(optional=True)
        wanted = {schema.GRASP_BOX_PRED: self._predictions,
                  schema.ACTION_HUMAN: self._human_marks,
                  schema.GRASP_OBB: self._obbs, schema.OBJECT_OBBS: self._obbs,
                  schema.GRASP_OBB_PRED: self._obb_predictions}
        shapes.update({name: optional[name] for name, on in wanted.items() if on})
        return shapes

    @property
    def path(self) -> Path:
        """The episode file: the `.partial` name until saved, the final name afterwards."""
        return self._path

    @property
    def meta(self) -> EpisodeMeta:
        """The metadata the episode was started with."""
        return self._meta

    def __len__(self) -> int:
        """Number of steps written so far."""
        return self._n_steps

    def _fail(self, reason: str) -> EpisodeError:
        return EpisodeError(self._path, reason)

    def _require_open(self, action: str) -> None:
        if self._state is not _State.OPEN:
            raise self._fail(f"cannot {action}: the writer is {self._state.value}")

    def _array(self, name: str, value: object, shape: tuple[int, ...]) -> np.ndarray:
        try:
            arr = np.asarray(value, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise self._fail(f"add_step: {name} is not numeric: {exc}") from None
        if arr.shape != shape:
            raise self._fail(f"add_step: {name} has shape {arr.shape}, expected {shape}")
        if not np.isfinite(arr).all():
            raise self._fail(f"add_step: {name} has non-finite values")
        return arr

    def _encode(self, cam: CameraInfo, image: object) -> np.ndarray:
        if not isinstance(image, np.ndarray) or image.dtype != np.uint8 \
                or image.shape != (cam.height, cam.width, 3):
            got = (f"{image.dtype} {image.shape}" if isinstance(image, np.ndarray)
                   else type(image).__name__)
            raise self._fail(f"add_step: images[{cam.name!r}] is {got}, expected uint8 "
                             f"{(cam.height, cam.width, 3)} RGB")
        bgr = cv2.cvtColor(np.ascontiguousarray(image), cv2.COLOR_RGB2BGR)  # OpenCV is BGR
        ok, buf = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, schema.JPEG_QUALITY])
        if not ok:
            raise self._fail(f"add_step: JPEG encoding of images[{cam.name!r}] failed")
        return np.asarray(buf, dtype=np.uint8).reshape(-1)

    def add_step(self, *, images: Mapping[str, np.ndarray],
                 extrinsics: Mapping[str, np.ndarray], qpos: np.ndarray, ee_pose: np.ndarray,
                 gripper: float | np.ndarray, grasp_box: np.ndarray, object_boxes: np.ndarray,
                 object_poses: np.ndarray, action: np.ndarray, timestamp: float,
                 grasp_box_pred: np.ndarray | None = None,
                 human: bool | None = None, grasp_obb: np.ndarray | None = None,
                 object_obbs: np.ndarray | None = None,
                 grasp_obb_pred: np.ndarray | None = None) -> None:
        """Append one control step. Everything is validated before anything is written.

        Args:
            images: camera -> (H, W, 3) uint8 RGB, one per camera.
            extrinsics: camera -> (4, 4) camera-to-base transform [m], one per camera.
            qpos: (N,) joint positions [rad or m]; ee_pose: (7,) x, y, z [m], qw, qx, qy, qz.
            gripper: opening in [0, 1], scalar or (1,); grasp_box: (6,) schema grasp box.
            object_boxes: (K, 6); object_poses: (K, 7) in the base frame.
            action: (A,) commanded action; timestamp: seconds since the start, non-decreasing.
            grasp_box_pred: (6,) the live detector's box, when opened with predictions=True.
            human: whether the operator commanded this step, when opened with human_marks=True.
            grasp_obb, object_obbs: (7,) and (K, 7) oriented boxes (schema.OBB_FIELDS), when
                opened with obbs=True.
            grasp_obb_pred: (7,) the live detector's rotated box, when opened with
                obb_predictions=True.

        Raises EpisodeError naming the field on a bad value, or if the writer is not open.
        """
        self._require_open("add_step")
        for kind, given in (("images", images), ("extrinsics", extrinsics)):
            if set(given) != set(self._cameras):
                raise self._fail(f"add_step: {kind} has cameras {sorted(given)}, expected "
                                 f"{sorted(self._cameras)}")
        shapes = self._step_shapes()
        if (grasp_box_pred is not None) != self._predictions:
            raise self._fail("add_step: grasp_box_pred must be given exactly when the writer "
                             "was opened with predictions=True")
        values: dict[str, object] = {
            schema.QPOS: qpos, schema.EE_POSE: ee_pose,
            schema.GRIPPER: np.reshape(np.asarray(gripper, dtype=object), -1),
            schema.GRASP_BOX: grasp_box, schema.OBJECT_BOXES: object_boxes,
            schema.OBJECT_POSES: object_poses, schema.ACTION: action,
            schema.TIMESTAMPS: timestamp,
        }
        if (human is not None) != self._human_marks:
            raise self._fail("add_step: human must be given exactly when the writer was "
                             "opened with human_marks=True")
        if (grasp_obb is not None) != self._obbs or (object_obbs is not None) != self._obbs:
            raise self._fail("add_step: grasp_obb and object_obbs must both be given exactly "
                             "when the writer was opened with obbs=True")
        if (grasp_obb_pred is not None) != self._obb_predictions:
            raise self._fail("add_step: grasp_obb_pred must be given exactly when the writer "
                             "was opened with obb_predictions=True")
        if grasp_box_pred is not None:
            values[schema.GRASP_BOX_PRED] = grasp_box_pred
        if grasp_obb_pred is not None:
            values[schema.GRASP_OBB_PRED] = grasp_obb_pred
        if grasp_obb is not None:
            values[schema.GRASP_OBB], values[schema.OBJECT_OBBS] = grasp_obb, object_obbs
        if human is not None:
            values[schema.ACTION_HUMAN] = float(bool(human))
        arrays = {name: self._array(name, v, shapes[name]) for name, v in values.items()}
        for name, arr in arrays.items():
            problems = range_problems(name, arr, len(self._meta.class_names), ("object",))
            if problems:
                raise self._fail(f"add_step: {name}: {'; '.join(problems)}")
        ts = float(arrays[schema.TIMESTAMPS])
        if ts < self._last_timestamp:
            raise self._fail(f"add_step: timestamp {ts} is before the previous step's "
                             f"{self._last_timestamp}")
        for cam in self._cameras:
            extr = self._array(f"extrinsics[{cam!r}]", extrinsics[cam], (4, 4))
            if not np.allclose(extr[3], (0.0, 0.0, 0.0, 1.0), atol=1e-6):
                raise self._fail(f"add_step: extrinsics[{cam!r}] last row is {extr[3]}, "
                                 "expected [0, 0, 0, 1] (transposed?)")
            arrays[f"{schema.EXTRINSICS}/{cam}"] = extr
        for cam, info in self._cameras.items():
            arrays[f"{schema.IMAGES}/{cam}"] = self._encode(info, images[cam])

        t = self._n_steps
        try:
            for name, value in arrays.items():
                ds = self._file[name]
                ds.resize(t + 1, axis=0)
                ds[t] = value
        except BaseException:
            # Some datasets may now be one step longer than others; refuse to go on.
            self._state = _State.BROKEN
            raise
        self._n_steps = t + 1
        self._last_timestamp = ts

    def save(self, success: bool, extra_attrs: Mapping[str, AttrValue] | None = None) -> Path:
        """Close the episode and publish it under its final name; returns that path.

        Args:
            success: the task-success verdict.
            extra_attrs: further scalar root attrs, e.g. {"grasp_attempts": 2}.

        The final name is the partial one without `.partial`, or, if that is taken, one with
        a further random suffix: an existing file is never replaced.
        """
        self._require_open("save")
        if self._n_steps == 0:
            raise self._fail("cannot save an episode with zero steps")
        extras = clean_extra_attrs(extra_attrs)
        try:
            self._file.attrs["success"] = bool(success)
            for key, value in extras.items():
                self._file.attrs[key] = value
            self._file.flush()
        except BaseException:
            self._state = _State.BROKEN
            raise
        self._file.close()
        self._state = _State.CLOSED
        fd = os.open(self._path, os.O_RDONLY)
        try:
            os.fsync(fd)  # data on disk before the name says "complete"
        finally:
            os.close(fd)
        partial = self._path
        final = partial.with_name(partial.name[: -len(schema.PARTIAL_SUFFIX)])
        try:
            self._path = _publish(partial, final)
        except OSError as exc:
            raise self._fail(f"could not publish the episode (left as {partial.name}): "
                             f"{exc}") from exc
        self._state = _State.SAVED
        _fsync_dir(self._path.parent)
        return self._path

    def discard(self) -> None:
        """Close and delete the partial file. Does nothing once saved or discarded."""
        if self._state in (_State.SAVED, _State.DISCARDED):
            return
        try:
            if self._file.id.valid:
                if self._state is _State.BROKEN:
                    # After a failed write (ENOSPC, EFBIG, EIO) h5py's close(), which first
                    # closes every open object, can crash HDF5 2.0 (a segfault); closing the
                    # file id alone cannot (tests/reliability/test_disk_full.py).
                    self._file.id.close()
                else:
                    self._file.close()
        finally:
            self._path.unlink(missing_ok=True)
            self._state = _State.DISCARDED

    def __enter__(self) -> EpisodeWriter:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        # Only a still-open writer is discarded: a file closed by a save() whose publishing
        # failed is complete and is left for the user to recover.
        if self._state in (_State.OPEN, _State.BROKEN):
            self.discard()
