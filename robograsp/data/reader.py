"""EpisodeReader: read-only access to one episode file laid out per `schema`.

Every problem with the file (unreadable, wrong format or version, missing attribute or
dataset, undecodable image) surfaces as an EpisodeError naming the file and the field; h5py's
and OpenCV's own errors never escape. The file is opened read-only and never modified.

The file is untrusted: a dataset is checked against the schema (shape, dtype, T) and the
read limit before it is read (`h5_guard`), a frame's length before it is read and its JPEG
header before it is decoded (`image_guard`), so a crafted file is refused, never a
MemoryError or a multi-GB allocation.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from functools import cached_property
from pathlib import Path
from types import TracebackType

import h5py
import numpy as np

from robograsp.data import h5_guard, image_guard, schema
from robograsp.data.meta import SCHEMA_ATTRS, CameraInfo, EpisodeInfo
from robograsp.errors import ConfigError, EpisodeError, FrameError, unknown_choice


def _py(value: object) -> object:
    """An HDF5 attribute value as a plain Python value."""
    if isinstance(value, bytes):
        return value.decode("utf-8", errors="replace")
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    return value


class EpisodeReader:
    """Opens and validates an episode file; use as a context manager or call `close()`."""

    def __init__(self, path: str | Path) -> None:
        """Open `path` and validate format, version and the required root attrs.

        Raises EpisodeError naming the file if it is missing, not HDF5 (or truncated), of
        another format or version, or lacks / has malformed required attributes.
        """
        self._path = Path(path)
        if not self._path.is_file():
            raise EpisodeError(self._path, "no such file" if not self._path.exists()
                               else "not a regular file")
        try:
            self._file = h5py.File(self._path, "r")
        except OSError:
            raise EpisodeError(self._path,
                               "not a readable HDF5 file (truncated or corrupt?)") from None
        try:
            self._info = self._read_info()
        except BaseException:
            self._file.close()
            raise

    def _fail(self, reason: str) -> EpisodeError:
        return EpisodeError(self._path, reason)

    def _read_info(self) -> EpisodeInfo:
        try:
            attrs = {key: _py(self._file.attrs[key]) for key in self._file.attrs}
        except (OSError, KeyError, ValueError, TypeError) as exc:
            raise self._fail(f"unreadable root attributes: {exc}") from None
        fmt = attrs.get("format")
        if fmt != schema.FORMAT:
            raise self._fail(f"attribute format is {fmt!r}, expected {schema.FORMAT!r} "
                             "(not a RoboGrasp episode?)")
        version = attrs.get("version")
        if not isinstance(version, int | np.integer) or int(version) not in \
                schema.READABLE_VERSIONS:
            raise self._fail(f"episode format version {version!r} found, but only versions "
                             f"{', '.join(map(str, schema.READABLE_VERSIONS))} are supported")
        missing = [name for name in schema.REQUIRED_ATTRS if name not in attrs]
        if missing:
            raise self._fail(f"missing required attribute(s): {', '.join(missing)}")
        lists: dict[str, tuple[str, ...]] = {}
        for name in schema.JSON_ATTRS:
            try:
                value = json.loads(str(attrs[name]))
            except json.JSONDecodeError:
                value = None
            if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
                raise self._fail(f"attribute {name} is not a JSON list of strings: "
                                 f"{attrs[name]!r}")
            lists[name] = tuple(value)
        self._camera_names = lists.pop("cameras")
        if len(set(self._camera_names)) != len(self._camera_names):
            raise self._fail(f"attribute cameras has duplicates: {self._camera_names}")
        success = attrs["success"]
        if not isinstance(success, bool):
            raise self._fail(f"attribute success is not a bool: {success!r}")
        prompt_box = attrs.get("prompt_box")
        try:
            return EpisodeInfo(
                task=str(attrs["task"]), target=str(attrs["target"]),
                robot=str(attrs["robot"]), source=str(attrs["source"]),
                fps=attrs["fps"],  # type: ignore[arg-type]  # validated by EpisodeMeta
                **lists,  # type: ignore[arg-type]
                prompt_box=None if prompt_box is None else tuple(prompt_box),  # type: ignore
                seed=attrs.get("seed"),  # type: ignore[arg-type]
                placement=attrs.get("placement"),  # type: ignore[arg-type]
                success=success, created=str(attrs["created"]),
                extras={k: v for k, v in attrs.items() if k not in SCHEMA_ATTRS},
            )
        except (ConfigError, TypeError) as exc:
            raise self._fail(f"invalid attribute: {exc}") from None

    @property
    def path(self) -> Path:
        return self._path

    @property
    def meta(self) -> EpisodeInfo:
        """The episode metadata (an EpisodeMeta) plus success, created and extras."""
        return self._info

    @property
    def camera_names(self) -> tuple[str, ...]:
        """Camera names from the `cameras` attr, in recording order."""
        return self._camera_names

    def _dataset(self, name: str) -> h5py.Dataset:
        key = name.strip("/")
        try:
            problem = h5_guard.link_problem(self._file, key)
            obj = None if problem else self._file.get(key)
        except (OSError, KeyError, ValueError, TypeError) as exc:
            raise self._fail(f"unreadable dataset {key!r}: {exc}") from None
        if problem:
            raise self._fail(problem)
        if not isinstance(obj, h5py.Dataset):
            raise self._fail(f"missing dataset {key!r}")
        return obj

    def has(self, name: str) -> bool:
        """Whether dataset `name` (a schema path, e.g. schema.QPOS) exists."""
        key = name.strip("/")
        try:
            return h5_guard.link_problem(self._file, key) is None \
                and isinstance(self._file.get(key), h5py.Dataset)
        except (OSError, KeyError, ValueError, TypeError):
            return False

    def __len__(self) -> int:
        """T, the number of steps (the length of /timestamps)."""
        ds = self._dataset(schema.TIMESTAMPS)
        self._check_numeric(ds, schema.TIMESTAMPS, (None,), None)
        return int(ds.shape[0])

    def _steps(self) -> int | None:
        """T, or None where /timestamps is missing or refused (its own read reports why)."""
        try:
            return len(self)
        except EpisodeError:
            return None

    def _expected_shape(self, key: str) -> tuple[int | None, ...] | None:
        """The schema shape of dataset `key` (None for T when unknown), or None for a dataset
        the schema does not name."""
        if key == schema.TIMESTAMPS:
            return (None,)
        trailing = {**self._info.step_shapes(),
                    **self._info.step_shapes(optional=True)}.get(key)
        if trailing is not None:
            return (self._steps(), *trailing)
        folder = key.rpartition("/")[0]
        if folder == schema.INTRINSICS:
            return (3, 3)
        if folder == schema.EXTRINSICS:
            return (self._steps(), 4, 4)
        return None

    def _check_numeric(self, ds: h5py.Dataset, key: str,
                       want: tuple[int | None, ...] | None, n_steps: int | None) -> None:
        try:
            problem = h5_guard.numeric_problem(ds, key, want, n_steps)
        except (OSError, ValueError, TypeError) as exc:  # an unreadable type or layout
            raise self._fail(f"unreadable dataset {key!r}: {exc}") from None
        if problem:
            raise self._fail(problem)

    def array(self, name: str) -> np.ndarray:
        """The whole dataset `name` (a schema path such as schema.QPOS) as a numpy array.

        Refused (EpisodeError) before reading if its shape disagrees with the schema and T
        or it would need more than schema.MAX_DATASET_BYTES.
        """
        key = name.strip("/")
        ds = self._dataset(key)
        want = self._expected_shape(key)
        per_step = want is not None and key.rpartition("/")[0] != schema.INTRINSICS
        self._check_numeric(ds, key, want, want[0] if want is not None and per_step else None)
        try:
            return np.asarray(ds[()])
        except (OSError, ValueError, TypeError) as exc:
            raise self._fail(f"unreadable dataset {key!r}: {exc}") from None

    def _camera(self, camera: str) -> str:
        if camera not in self._camera_names:
            raise self._fail(unknown_choice("camera", camera, self._camera_names))
        return camera

    @cached_property
    def cameras(self) -> dict[str, CameraInfo]:
        """Camera name -> CameraInfo (size from the image dataset attrs, K from intrinsics)."""
        cams: dict[str, CameraInfo] = {}
        for name in self._camera_names:
            ds = self._images_dataset(name)
            try:
                cams[name] = CameraInfo(name, _py(ds.attrs.get("width")),  # type: ignore
                                        _py(ds.attrs.get("height")),  # type: ignore
                                        self.intrinsics(name))
            except ConfigError as exc:
                raise self._fail(f"dataset {ds.name!r}: {exc}") from None
        return cams

    def _images_dataset(self, camera: str) -> h5py.Dataset:
        ds = self._dataset(f"{schema.IMAGES}/{self._camera(camera)}")
        try:
            problem = h5_guard.frames_problem(ds, ds.name.strip("/"))
        except (OSError, ValueError, TypeError) as exc:
            raise self._fail(f"unreadable dataset {ds.name!r}: {exc}") from None
        if problem:
            raise self._fail(problem)
        encoding = _py(ds.attrs.get("encoding"))
        if encoding != schema.IMAGE_ENCODING:
            raise self._fail(f"dataset {ds.name!r}: encoding {encoding!r}, expected "
                             f"{schema.IMAGE_ENCODING!r}")
        return ds

    def num_images(self, camera: str) -> int:
        """Number of stored frames for `camera` (T in a valid episode)."""
        return int(self._images_dataset(camera).shape[0])

    def decode(self, camera: str, buf: np.ndarray, t: int) -> np.ndarray:
        """Decode one stored JPEG of `camera` (frame index `t`, for messages) to RGB, after
        checking its header against the camera's recorded size (image_guard)."""
        info = self.cameras[camera]
        try:
            return image_guard.decode_jpeg(np.asarray(buf, dtype=np.uint8), info.width,
                                           info.height, where=f"{schema.IMAGES}/{camera}: "
                                                              f"frame {t}")
        except FrameError as exc:
            raise self._fail(str(exc)) from exc

    def encoded_image(self, camera: str, t: int) -> np.ndarray:
        """Frame `t` of `camera` as stored: (n_bytes,) uint8 JPEG. IndexError if out of range.

        Its length is read from the HDF5 descriptor first: over image_guard's
        MAX_ENCODED_BYTES it is refused unread.
        """
        ds = self._images_dataset(camera)
        n = ds.shape[0]
        if not -n <= t < n:
            raise IndexError(f"{self._path}: frame {t} out of range for {n} frames")
        where = f"{schema.IMAGES}/{camera}: frame {t}"
        try:
            length = h5_guard.frame_length(ds, t % n)
            if length > image_guard.MAX_ENCODED_BYTES:
                raise self._fail(f"{where} is {length} bytes, over the "
                                 f"{image_guard.MAX_ENCODED_BYTES // 2**20} MiB frame limit")
            return np.asarray(ds[t], dtype=np.uint8)
        except (OSError, ValueError) as exc:
            raise self._fail(f"{where} unreadable: {exc}") from None

    def image(self, camera: str, t: int) -> np.ndarray:
        """Frame `t` of `camera` as (H, W, 3) uint8 RGB. Raises IndexError if out of range."""
        return self.decode(camera, self.encoded_image(camera, t), t)

    def images(self, camera: str) -> Iterator[np.ndarray]:
        """Every frame of `camera` in order, each (H, W, 3) uint8 RGB."""
        for t in range(self.num_images(camera)):
            yield self.image(camera, t)

    def intrinsics(self, camera: str) -> np.ndarray:
        """Pinhole K of `camera`, (3, 3) float64 [px]."""
        k = self.array(f"{schema.INTRINSICS}/{self._camera(camera)}")
        if k.shape != (3, 3):
            raise self._fail(f"{schema.INTRINSICS}/{camera} has shape {k.shape}, expected (3, 3)")
        return k.astype(np.float64, copy=False)

    def extrinsics(self, camera: str) -> np.ndarray:
        """Camera-to-base transforms of `camera`, (T, 4, 4) float64 [m]."""
        return self.array(f"{schema.EXTRINSICS}/{self._camera(camera)}")

    def close(self) -> None:
        if self._file.id.valid:
            self._file.close()

    def __enter__(self) -> EpisodeReader:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()


def open_episode(path: str | Path) -> EpisodeReader:
    """Open and validate an episode; same as EpisodeReader(path)."""
    return EpisodeReader(path)
