"""Episode metadata types and the value checks that writer, reader and checker share.

The range checks live here (not in `check.py`) so that the writer refuses exactly what the
checker would later flag: a file the writer publishes always passes `check_episode`.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType

import numpy as np

from robograsp.data import schema
from robograsp.errors import ConfigError

# Tolerance on | |q| - 1 | for the ee_pose quaternion; MuJoCo normalises to ~1e-12, so 1e-3
# only trips on real bugs (unnormalised or wrongly ordered data), not rounding.
QUAT_NORM_TOL = 1e-3

# Scalar attribute values the writer accepts as extras (HDF5 stores them natively).
AttrValue = bool | int | float | str
# Root attrs that map onto EpisodeMeta / EpisodeInfo fields; anything else is an extra.
SCHEMA_ATTRS = frozenset(schema.REQUIRED_ATTRS) | {"prompt_box", "seed", "placement"}


def _names(field_name: str, value: object, *, allow_empty: bool = False) -> tuple[str, ...]:
    """Normalise a sequence of names to a tuple, rejecting non-strings, blanks and duplicates."""
    if isinstance(value, str) or not hasattr(value, "__iter__"):
        raise ConfigError(f"{field_name} must be a sequence of names, got {value!r}")
    names = tuple(value)  # type: ignore[call-overload]
    if not names and not allow_empty:
        raise ConfigError(f"{field_name} must not be empty")
    for name in names:
        if not isinstance(name, str) or not name.strip():
            raise ConfigError(f"{field_name} entries must be non-empty strings, got {name!r}")
    dupes = sorted({n for n in names if names.count(n) > 1})
    if dupes:
        raise ConfigError(f"{field_name} has duplicate entries: {', '.join(dupes)}")
    return names


def _optional_int(field_name: str, value: object) -> int | None:
    if value is None:
        return None
    # bool is an int subclass; a True seed is certainly a bug.
    if isinstance(value, bool) or not isinstance(value, int | np.integer):
        raise ConfigError(f"{field_name} must be an integer or None, got {value!r}")
    return int(value)


def _where(mask: np.ndarray, dims: tuple[str, ...] = ("step",)) -> str:
    """Where a boolean mask over leading dims is true: ' at step 3 (2 steps)' or
    ' at step 1, object 0 (3 entries)'; empty for a 0-d mask (a single step)."""
    if mask.ndim == 0:
        return ""
    idx = np.argwhere(mask)
    first = ", ".join(f"{dim} {int(i)}" for dim, i in zip(dims, idx[0]))
    if len(idx) == 1:
        count = f"1 {dims[0]}" if mask.ndim == 1 else "1 entry"
    else:
        count = f"{len(idx)} {dims[0]}s" if mask.ndim == 1 else f"{len(idx)} entries"
    return f" at {first} ({count})"


def _class_id_problems(class_id: np.ndarray, n_classes: int,
                       dims: tuple[str, ...]) -> list[str]:
    bad_id = (class_id != np.round(class_id)) | (class_id < 0) | (class_id >= n_classes)
    if bad_id.any():
        return [f"class_id is not an integer index into class_names (0..{n_classes - 1})"
                + _where(bad_id, dims)]
    return []


def box_problems(boxes: np.ndarray, n_classes: int,
                 dims: tuple[str, ...] = ("step", "object")) -> list[str]:
    """Range problems in grasp boxes.

    Args:
        boxes: (..., 6) float, fields per schema.GRASP_BOX_FIELDS.
        n_classes: len(class_names); class_id must be an integer in [0, n_classes).
        dims: names of the leading dims, for the location in messages ("step 3, object 1").

    Every row is checked, "no box" rows included: they must be schema.NO_BOX-like (in range).
    """
    problems = _class_id_problems(boxes[..., 0], n_classes, dims)
    for i, name in enumerate(schema.GRASP_BOX_FIELDS[1:], start=1):
        vals = boxes[..., i]
        bad = (vals < 0.0) | (vals > 1.0)
        if bad.any():
            problems.append(f"{name} outside [0, 1]" + _where(bad, dims))
    return problems


# An oriented box is not clipped to the image, so its centre and sides may pass the edge a
# little; these bounds refuse only what no camera view produces (a box far off the image).
_OBB_CENTRE = schema.OBB_CENTRE_BOUNDS
_OBB_SIDE = schema.OBB_SIDE_BOUNDS


def obb_problems(obbs: np.ndarray, n_classes: int,
                 dims: tuple[str, ...] = ("step", "object")) -> list[str]:
    """Range problems in (..., 7) oriented boxes (schema.OBB_FIELDS): the class id as in
    box_problems, the centre and sides in loose image bounds, w >= h, the angle in
    [0, pi) and the confidence in [0, 1]."""
    problems = _class_id_problems(obbs[..., 0], n_classes, dims)
    checks = {"cx": (obbs[..., 1], *_OBB_CENTRE), "cy": (obbs[..., 2], *_OBB_CENTRE),
              "w": (obbs[..., 3], *_OBB_SIDE), "h": (obbs[..., 4], *_OBB_SIDE),
              "confidence": (obbs[..., 6], 0.0, 1.0)}
    for name, (vals, lo, hi) in checks.items():
        bad = (vals < lo) | (vals > hi)
        if bad.any():
            problems.append(f"obb {name} outside [{lo}, {hi}]" + _where(bad, dims))
    angle = obbs[..., 5]
    bad = (angle < 0.0) | (angle >= np.pi)
    if bad.any():
        problems.append("obb angle outside [0, pi)" + _where(bad, dims))
    bad = obbs[..., 4] > obbs[..., 3] + 1e-9
    if bad.any():
        problems.append("obb h > w (w is the long side)" + _where(bad, dims))
    return problems


def quat_problems(poses: np.ndarray) -> list[str]:
    """Problems in the quaternion part (qw, qx, qy, qz = columns 3:7) of (..., 7) poses."""
    norm = np.linalg.norm(poses[..., 3:7], axis=-1)
    bad = np.abs(norm - 1.0) > QUAT_NORM_TOL
    if bad.any():
        return [f"quaternion norm differs from 1 by more than {QUAT_NORM_TOL:g}" + _where(bad)]
    return []


def gripper_problems(gripper: np.ndarray) -> list[str]:
    """Problems in (..., 1) gripper openings, which must lie in [0, 1]."""
    bad = ((gripper < 0.0) | (gripper > 1.0)).any(axis=-1)
    return ["opening outside [0, 1]" + _where(bad)] if bad.any() else []


def range_problems(name: str, values: np.ndarray, n_classes: int,
                   dims: tuple[str, ...] = ("step", "object")) -> list[str]:
    """Value-range problems of dataset `name` (a schema path) holding finite `values`.

    `values` is the whole (T, ...) dataset, or one step with `dims=("object",)`; datasets
    without a range rule have no problems.
    """
    if name in (schema.GRASP_BOX, schema.GRASP_BOX_PRED, schema.OBJECT_BOXES):
        return box_problems(values, n_classes, dims)
    if name in (schema.GRASP_OBB, schema.GRASP_OBB_PRED, schema.OBJECT_OBBS):
        return obb_problems(values, n_classes, dims)
    if name == schema.GRIPPER:
        return gripper_problems(values)
    if name == schema.EE_POSE:
        return quat_problems(values)
    if name == schema.ACTION_HUMAN:
        bad = (values != 0.0) & (values != 1.0)
        return ["human mark is neither 0 nor 1" + _where(bad)] if bad.any() else []
    return []


def clean_extra_attrs(extra: Mapping[str, object] | None) -> dict[str, AttrValue]:
    """Validate extra root attrs (e.g. grasp_attempts): scalars that shadow no schema attr."""
    cleaned: dict[str, AttrValue] = {}
    for key, value in (extra or {}).items():
        if key in SCHEMA_ATTRS:
            raise ConfigError(f"extra_attrs[{key!r}] would overwrite a schema attribute")
        if isinstance(value, np.generic):
            value = value.item()
        if not isinstance(value, bool | int | float | str):
            raise ConfigError(f"extra_attrs[{key!r}] must be bool, int, float or str, got "
                              f"{type(value).__name__}")
        if isinstance(value, float) and not math.isfinite(value):
            raise ConfigError(f"extra_attrs[{key!r}] is not finite")
        cleaned[key] = value
    return cleaned


@dataclass(frozen=True)
class EpisodeMeta:
    """Everything about an episode that is fixed before its first step (the root attrs).

    Sequences are normalised to tuples; `fps` [Hz] to float. `prompt_box` is a grasp box
    (schema.GRASP_BOX_FIELDS) given only for prompted tasks. Raises ConfigError naming the
    offending field.
    """

    task: str
    target: str
    robot: str
    source: str
    fps: float
    class_names: tuple[str, ...]
    action_layout: tuple[str, ...]
    joint_names: tuple[str, ...]
    object_names: tuple[str, ...]
    prompt_box: tuple[float, ...] | None = None
    seed: int | None = None
    placement: int | None = None

    def __post_init__(self) -> None:
        for name in ("task", "target", "robot"):
            value = getattr(self, name)
            if not isinstance(value, str) or not value.strip():
                raise ConfigError(f"{name} must be a non-empty string, got {value!r}")
        if self.source not in schema.SOURCES:
            raise ConfigError(
                f"source: unknown source {self.source!r}; valid: {', '.join(schema.SOURCES)}"
            )
        fps = self.fps
        if isinstance(fps, bool) or not isinstance(fps, int | float | np.number):
            raise ConfigError(f"fps must be a number, got {fps!r}")
        if not math.isfinite(float(fps)) or float(fps) <= 0:
            raise ConfigError(f"fps must be finite and > 0, got {fps!r}")
        # Frozen: normalised values have to go through object.__setattr__.
        object.__setattr__(self, "fps", float(fps))
        for name in ("class_names", "action_layout", "joint_names", "object_names"):
            object.__setattr__(self, name, _names(name, getattr(self, name)))
        if self.prompt_box is not None:
            try:
                box = np.asarray(self.prompt_box, dtype=np.float64)
            except (TypeError, ValueError) as exc:
                raise ConfigError(f"prompt_box must be 6 numbers: {exc}") from None
            if box.shape != (len(schema.GRASP_BOX_FIELDS),):
                raise ConfigError(
                    f"prompt_box must have 6 values {schema.GRASP_BOX_FIELDS}, "
                    f"got shape {box.shape}"
                )
            if not np.isfinite(box).all():
                raise ConfigError("prompt_box has non-finite values")
            problems = box_problems(box, len(self.class_names))
            if problems:
                raise ConfigError(f"prompt_box: {'; '.join(problems)}")
            object.__setattr__(self, "prompt_box", tuple(float(v) for v in box))
        object.__setattr__(self, "seed", _optional_int("seed", self.seed))
        object.__setattr__(self, "placement", _optional_int("placement", self.placement))

    def root_attrs(self) -> dict[str, object]:
        """These fields as HDF5 root attrs: name lists as JSON, None fields left out."""
        attrs: dict[str, object] = {name: getattr(self, name)
                                    for name in ("task", "target", "robot", "source", "fps")}
        for name in ("class_names", "action_layout", "joint_names", "object_names"):
            attrs[name] = json.dumps(list(getattr(self, name)))
        if self.prompt_box is not None:
            attrs["prompt_box"] = np.asarray(self.prompt_box, dtype=np.float64)
        attrs.update({name: getattr(self, name) for name in ("seed", "placement")
                      if getattr(self, name) is not None})
        return attrs

    def step_shapes(self, optional: bool = False) -> dict[str, tuple[int, ...]]:
        """schema.STEP_ARRAYS (or, with `optional`, schema.OPTIONAL_STEP_ARRAYS) with N, K,
        A resolved: dataset path -> per-step shape."""
        sizes = {"N": len(self.joint_names), "K": len(self.object_names),
                 "A": len(self.action_layout)}
        arrays = schema.OPTIONAL_STEP_ARRAYS if optional else schema.STEP_ARRAYS
        return {name: tuple(sizes[d] if isinstance(d, str) else d for d in shape)
                for name, shape in arrays.items()}


@dataclass(frozen=True)
class EpisodeInfo(EpisodeMeta):
    """An EpisodeMeta as read back, plus what is known only once the episode is over.

    `created` is the ISO-8601 UTC start time; `extras` holds every other root attr (for
    example grasp_attempts), numpy scalars converted to Python values, arrays to lists.
    """

    success: bool = field(kw_only=True)
    created: str = field(kw_only=True)
    extras: Mapping[str, object] = field(kw_only=True, default_factory=dict)

    def __post_init__(self) -> None:
        super().__post_init__()
        # A read-only view so the frozen info cannot be mutated through its extras.
        object.__setattr__(self, "extras", MappingProxyType(dict(self.extras)))

    def episode_meta(self) -> EpisodeMeta:
        """The plain EpisodeMeta, e.g. to write a derived episode with the same setup."""
        return EpisodeMeta(
            task=self.task,
            target=self.target,
            robot=self.robot,
            source=self.source,
            fps=self.fps,
            class_names=self.class_names,
            action_layout=self.action_layout,
            joint_names=self.joint_names,
            object_names=self.object_names,
            prompt_box=self.prompt_box,
            seed=self.seed,
            placement=self.placement,
        )


@dataclass(frozen=True, eq=False)
class CameraInfo:
    """A camera as recorded: name, image size [px] and pinhole intrinsics K (3, 3) [px].

    `intrinsics` is stored as a read-only float64 copy. Equality compares values.
    """

    name: str
    width: int
    height: int
    intrinsics: np.ndarray

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name.strip() or "/" in self.name:
            raise ConfigError(f"camera name must be a non-empty string without '/', got "
                              f"{self.name!r}")
        for name in ("width", "height"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | np.integer) or value <= 0:
                raise ConfigError(f"camera {self.name!r}: {name} must be a positive integer, "
                                  f"got {value!r}")
            object.__setattr__(self, name, int(value))
        k = np.array(self.intrinsics, dtype=np.float64)  # copy: caller keeps theirs mutable
        if k.shape != (3, 3) or not np.isfinite(k).all():
            raise ConfigError(f"camera {self.name!r}: intrinsics must be a finite (3, 3) "
                              f"matrix, got shape {k.shape}")
        k.setflags(write=False)
        object.__setattr__(self, "intrinsics", k)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, CameraInfo):
            return NotImplemented
        return (self.name, self.width, self.height) == (other.name, other.width, other.height) \
            and bool(np.array_equal(self.intrinsics, other.intrinsics))

    def __hash__(self) -> int:
        return hash((self.name, self.width, self.height))
