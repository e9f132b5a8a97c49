"""`robograsp dataset import --format lerobot`: a local LeRobotDataset v3.0 -> episodes.

The inverse of `lerobot.py`, for its layout, which is LeRobot's own (meta/info.json,
meta/tasks.parquet, meta/episodes/*/*.parquet, data/*/*.parquet, videos/<key>/*/*.mp4).
Read with pyarrow and PyAV only. Each LeRobot episode becomes one episode file written by
`EpisodeWriter` (frames decoded from the videos and stored as JPEG, as the format has it);
the field mapping is `fields.py` read backwards:

    observation.state (by name x..qz, gripper)  -> ee_pose + gripper
    action (names)                              -> action, action_layout
    observation.grasp_box / _pred / prompt_box  -> grasp_box / grasp_box_pred / prompt_box
    <any video feature>, e.g. observation.images.front -> camera "front"
    task string "T: pick up the X" (+ episode columns robograsp/target, success, source)
                                                -> task, target, success, source

A feature nothing maps to is named on stderr and skipped. `observation.state` with the ee
pose names, `action` and at least one video feature are required: without one the import
fails naming the dataset and the feature. What LeRobot does not carry (qpos, object poses,
camera intrinsics / extrinsics) is written as placeholders that the root attr `unrecorded`
lists (docs/datasets.md, "Import"). The episodes are written into a temp folder beside OUT
and renamed at the end.
"""

from __future__ import annotations

import json
import math
import os
import re
import sys
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import av
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from tqdm import tqdm

from robograsp.data import schema
from robograsp.data.export import fields
from robograsp.data.export.source import atomic_dir, refuse_existing
from robograsp.data.meta import CameraInfo, EpisodeMeta
from robograsp.data.writer import EpisodeWriter
from robograsp.errors import ConfigError, EpisodeError

STATE = "observation.state"
ACTION = "action"
BOX_FEATURES = {"observation.grasp_box": "grasp_box",
                "observation.grasp_box_pred": "grasp_box_pred",
                "observation.prompt_box": "prompt_box"}
# Columns LeRobot adds to every frame; used for ordering, not stored as data.
INDEX_FEATURES = frozenset(fields.LEROBOT_DEFAULT_FEATURES)
# Root attr naming the datasets that hold placeholders, not recorded values.
UNRECORDED = "qpos, object_poses, camera_intrinsics, camera_extrinsics"
IDENTITY_POSE = (0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0)
_SAFE_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]*")


class LeRobotImportError(EpisodeError):
    """The source dataset is unreadable or lacks a required feature; `path` is its root."""


@dataclass(frozen=True)
class LeRobotImportConfig:
    src: Path
    out: Path


@dataclass(frozen=True)
class ImportResult:
    format: str
    out: Path
    episodes: int
    frames: int
    tasks: tuple[str, ...]
    skipped: tuple[str, ...] = field(default=())

    def to_json(self) -> dict[str, object]:
        return {"format": self.format, "out": str(self.out), "episodes": self.episodes,
                "frames": self.frames, "tasks": list(self.tasks), "skipped": list(self.skipped)}


def _names(feature: dict[str, object]) -> list[str] | None:
    """A feature's `names`: a list, or LeRobot's older {"motors": [...]} form."""
    names = feature.get("names")
    if isinstance(names, dict):
        names = next((v for v in names.values() if isinstance(v, list)), None)
    if isinstance(names, list) and all(isinstance(n, str) for n in names):
        return list(names)
    return None


def _width(feature: dict[str, object]) -> int:
    shape = feature.get("shape") or [1]
    return int(np.prod(shape))  # type: ignore[arg-type]


@dataclass(frozen=True)
class _Layout:
    """What the import reads from the dataset's features."""

    fps: float
    robot: str
    state_width: int
    state_index: tuple[int, ...]        # columns of observation.state: x..qz, gripper
    action_layout: tuple[str, ...]
    boxes: tuple[str, ...]              # present box features (keys of BOX_FEATURES)
    cameras: dict[str, tuple[str, int, int]]  # camera -> (feature key, width, height)
    video_path: str
    skipped: tuple[str, ...]


def _camera_name(key: str) -> str:
    for prefix in ("observation.images.", "observation."):
        if key.startswith(prefix) and len(key) > len(prefix):
            key = key[len(prefix):]
            break
    return key.replace("/", "_")


def _layout(src: Path, info: dict[str, object],
            warn: Callable[[str], None]) -> _Layout:
    def fail(reason: str) -> LeRobotImportError:
        return LeRobotImportError(src, reason)

    version = str(info.get("codebase_version", ""))
    if not version.startswith("v3"):
        raise fail(f"codebase_version is {version or 'missing'!r}; only the LeRobot v3.0 "
                   "layout is read (convert older datasets with LeRobot's "
                   "convert_dataset_v21_to_v30)")
    feats = info.get("features")
    if not isinstance(feats, dict):
        raise fail("meta/info.json has no 'features'")
    fps = info.get("fps")
    if isinstance(fps, bool) or not isinstance(fps, int | float) or not fps > 0:
        raise fail(f"meta/info.json fps is {fps!r}, not a rate > 0")

    skipped: list[str] = []

    def skip(key: str, why: str) -> None:
        ft = feats[key]
        skipped.append(key)
        warn(f"skipping feature {key!r} ({ft.get('dtype')} {ft.get('shape')}): {why}")

    if STATE not in feats:
        raise fail(f"no {STATE!r} feature: it is required (the ee pose "
                   f"{', '.join(fields.STATE_NAMES)})")
    state_names = _names(feats[STATE])
    missing = [n for n in fields.STATE_NAMES if n not in (state_names or [])]
    if missing:
        raise fail(f"feature {STATE!r} has names {state_names}; the episode format needs "
                   f"{', '.join(fields.STATE_NAMES)} (missing: {', '.join(missing)})")
    assert state_names is not None
    state_index = tuple(state_names.index(n) for n in fields.STATE_NAMES)
    extra_state = [n for n in state_names if n not in fields.STATE_NAMES]
    if extra_state:
        warn(f"skipping {STATE!r} entries {extra_state}: not in the episode format")

    if ACTION not in feats:
        raise fail(f"no {ACTION!r} feature: it is required (the commanded action per frame)")
    layout = _names(feats[ACTION])
    if layout is None or len(layout) != _width(feats[ACTION]):
        layout = [f"action_{i}" for i in range(_width(feats[ACTION]))]
        warn(f"feature {ACTION!r} has no names; action_layout is {', '.join(layout)}")

    cameras: dict[str, tuple[str, int, int]] = {}
    boxes: list[str] = []
    for key, ft in feats.items():
        if key in (STATE, ACTION) or key in INDEX_FEATURES:
            continue
        if ft.get("dtype") == "video":
            shape = ft.get("shape")
            names = _names(ft) or ["height", "width", "channels"]
            if not (isinstance(shape, list) and len(shape) == 3):
                skip(key, "a video feature without an (H, W, C) shape")
                continue
            dims = dict(zip(names, shape))
            h, w, c = (dims.get("height", shape[0]), dims.get("width", shape[1]),
                       dims.get("channels", shape[2]))
            if c != 3:
                skip(key, f"{c} channels; episodes hold RGB frames")
                continue
            cam = _camera_name(key)
            if cam in cameras:
                skip(key, f"a second video feature named camera {cam!r}")
                continue
            cameras[cam] = (key, int(w), int(h))
        elif key in BOX_FEATURES:
            if _width(ft) != len(schema.GRASP_BOX_FIELDS):
                skip(key, f"not a {len(schema.GRASP_BOX_FIELDS)}-value grasp box")
                continue
            boxes.append(key)
        elif ft.get("dtype") == "image":
            skip(key, "images stored in the parquet files are not read (only video features)")
        else:
            skip(key, "no field of the episode format maps to it")
    if not cameras:
        raise fail("no camera: at least one video feature (e.g. observation.images.front) "
                   "is required")
    video_path = info.get("video_path")
    if not isinstance(video_path, str):
        raise fail("meta/info.json has no video_path")
    robot = info.get("robot_type")
    return _Layout(fps=float(fps), robot=str(robot) if robot else "unknown",
                   state_width=len(state_names), state_index=state_index, action_layout=tuple(layout), boxes=tuple(boxes),
                   cameras=cameras, video_path=video_path, skipped=tuple(skipped))


def _parquets(src: Path, folder: str) -> list[Path]:
    return sorted((src / folder).glob("chunk-*/file-*.parquet"))


def _tasks(src: Path) -> dict[int, str]:
    path = src / "meta" / "tasks.parquet"
    if not path.is_file():
        raise LeRobotImportError(src, "no meta/tasks.parquet")
    table = pq.read_table(path)
    names = [n for n in ("task", "__index_level_0__") if n in table.column_names]
    if "task_index" not in table.column_names or not names:
        raise LeRobotImportError(src, "meta/tasks.parquet has no task_index / task columns")
    return dict(zip(table.column("task_index").to_pylist(), table.column(names[0]).to_pylist()))


def _matrix(col: pa.ChunkedArray | pa.Array, width: int) -> np.ndarray:
    """A column of fixed or variable lists (or scalars when width is 1) -> (N, width)."""
    arr = col.combine_chunks() if isinstance(col, pa.ChunkedArray) else col
    if pa.types.is_list(arr.type) or pa.types.is_large_list(arr.type) or \
            pa.types.is_fixed_size_list(arr.type):
        flat = arr.flatten().to_numpy(zero_copy_only=False)
    else:
        flat = arr.to_numpy(zero_copy_only=False)
    if flat.size != len(arr) * width:
        raise ValueError(f"{flat.size} values for {len(arr)} rows of {width}")
    return flat.astype(np.float64).reshape(len(arr), width)


class _Frames:
    """The frames of one camera, decoded in file order; episodes usually follow each other,
    so each file is decoded once."""

    def __init__(self, src: Path, key: str, fps: float) -> None:
        self.src, self.key, self.tol = src, key, 0.5 / fps
        self.path: Path | None = None
        self.container: av.container.InputContainer | None = None
        self.frames: Iterator[av.VideoFrame] | None = None
        self.pending: tuple[float, np.ndarray] | None = None
        self.last = -math.inf

    def _open(self, path: Path) -> None:
        self.close()
        if not path.is_file():
            raise LeRobotImportError(self.src, f"{self.key}: video {path.relative_to(self.src)}"
                                               " is missing")
        self.path = path
        self.container = av.open(str(path))
        stream = self.container.streams.video[0]
        self.frames = self.container.decode(stream)
        self.pending, self.last = None, -math.inf

    def _next(self) -> tuple[float, np.ndarray] | None:
        if self.pending is not None:
            item, self.pending = self.pending, None
            return item
        assert self.frames is not None
        frame = next(self.frames, None)
        if frame is None:
            return None
        t = float(frame.time) if frame.time is not None else self.last + 2 * self.tol
        self.last = t
        return t, frame.to_ndarray(format="rgb24")

    def episode(self, path: Path, start: float, n: int) -> Iterator[np.ndarray]:
        """The n frames from timestamp `start` of `path`."""
        if path != self.path or start < self.last - self.tol:
            self._open(path)
        got = 0
        while got < n:
            item = self._next()
            if item is None:
                raise LeRobotImportError(
                    self.src, f"{self.key}: {path.relative_to(self.src)} ends after {got} of "
                              f"the episode's {n} frames (from {start:.3f} s)")
            t, rgb = item
            if t < start - self.tol:
                continue
            got += 1
            yield rgb

    def close(self) -> None:
        if self.container is not None:
            self.container.close()
        self.container = self.frames = self.path = None


class _Data:
    """The frame table, one parquet file at a time."""

    def __init__(self, src: Path, columns: list[str]) -> None:
        self.src, self.columns = src, columns
        self.path: Path | None = None
        self.table: pa.Table | None = None
        self.episode_index: np.ndarray | None = None

    def rows(self, path: Path, episode: int) -> pa.Table:
        if path != self.path:
            if not path.is_file():
                raise LeRobotImportError(self.src, f"data file {path.relative_to(self.src)} "
                                                   "is missing")
            have = pq.read_schema(path).names
            gone = [c for c in self.columns if c not in have]
            if gone:
                raise LeRobotImportError(self.src, f"{path.relative_to(self.src)} has no "
                                                   f"column {gone[0]!r}")
            self.path, self.table = path, pq.read_table(path, columns=self.columns)
            self.episode_index = self.table.column("episode_index").to_numpy()
        assert self.table is not None and self.episode_index is not None
        rows = self.table.filter(pa.array(self.episode_index == episode))
        if "frame_index" in rows.column_names:
            rows = rows.take(pa.array(np.argsort(rows.column("frame_index").to_numpy(),
                                                 kind="stable")))
        return rows


def _task_and_target(text: str, row: dict[str, object]) -> tuple[str, str]:
    parsed = fields.parse_task_string(text)
    target = row.get("robograsp/target")
    if parsed is not None:
        task, said = parsed
        return task, str(target) if target else said
    slug = re.sub(r"[^A-Za-z0-9_.-]+", "_", text.strip()).strip("_.-")[:48] or "lerobot"
    return slug, str(target) if target else "target"


def _class_names(task: str, target: str, boxes: list[np.ndarray]) -> tuple[str, ...]:
    from robograsp.tasks.registry import TASK_NAMES, get_task

    if task in TASK_NAMES:
        return get_task(task).class_names
    ids = [int(b[:, 0].max()) for b in boxes if len(b)]
    top = max(ids, default=0)
    return (target,) if top == 0 else tuple(f"class_{i}" for i in range(top + 1))


def _file_name(row: dict[str, object], task: str, index: int, taken: Path) -> str:
    name = row.get("robograsp/file")
    if isinstance(name, str) and _SAFE_NAME.fullmatch(name) and \
            name.endswith(schema.FILE_SUFFIX) and not (taken / name).exists():
        return name
    return f"{task}_lerobot_{index:06d}{schema.FILE_SUFFIX}"


def _stderr(message: str) -> None:
    print(f"robograsp dataset import: {message}", file=sys.stderr)


def import_lerobot(cfg: LeRobotImportConfig, *, progress: bool = False,
                   warn: Callable[[str], None] = _stderr) -> ImportResult:
    """Write every episode of the LeRobot v3.0 dataset at cfg.src as an episode file in the
    new folder cfg.out.

    Raises LeRobotImportError naming the dataset and the missing or bad feature / file,
    ConfigError for an existing non-empty cfg.out. Nothing is left at cfg.out on failure.
    """
    src, out = Path(cfg.src), Path(cfg.out)
    refuse_existing(out)
    info_path = src / "meta" / "info.json"
    if not info_path.is_file():
        raise LeRobotImportError(src, "no meta/info.json: not a LeRobot dataset folder")
    try:
        info = json.loads(info_path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise LeRobotImportError(src, f"meta/info.json is unreadable: {exc}") from None
    layout = _layout(src, info, warn)
    tasks = _tasks(src)
    episode_files = _parquets(src, "meta/episodes")
    if not episode_files:
        raise LeRobotImportError(src, "no meta/episodes/chunk-*/file-*.parquet")
    episodes = sorted((r for p in episode_files for r in pq.read_table(p).to_pylist()),
                      key=lambda r: int(r["episode_index"]))
    columns = ["episode_index", STATE, ACTION, *layout.boxes,
               *(c for c in ("frame_index", "timestamp", "task_index")
                 if c in info["features"])]
    data = _Data(src, columns)
    decoders = {cam: _Frames(src, key, layout.fps) for cam, (key, _, _) in
                layout.cameras.items()}
    frames_total = 0
    seen_tasks: dict[str, None] = {}
    try:
        with atomic_dir(out) as tmp:
            for row in tqdm(episodes, desc="import lerobot", unit="ep", disable=not progress):
                frames_total += _import_episode(src, tmp, row, layout, tasks, data, decoders,
                                                seen_tasks)
    finally:
        for d in decoders.values():
            d.close()
    return ImportResult("lerobot", out, len(episodes), frames_total, tuple(seen_tasks),
                        layout.skipped)


def _import_episode(src: Path, tmp: Path, row: dict[str, object], layout: _Layout,
                    tasks: dict[int, str], data: _Data, decoders: dict[str, _Frames],
                    seen_tasks: dict[str, None]) -> int:
    index = int(row["episode_index"])  # type: ignore[arg-type]

    def fail(reason: str) -> LeRobotImportError:
        return LeRobotImportError(src, f"episode {index}: {reason}")

    try:
        path = src / "data" / f"chunk-{int(row['data/chunk_index']):03d}" / \
            f"file-{int(row['data/file_index']):03d}.parquet"
    except (KeyError, TypeError, ValueError):
        raise fail("the episode row has no data/chunk_index, data/file_index") from None
    rows = data.rows(path, index)
    n = rows.num_rows
    if n < 1:
        raise fail(f"no frames in {path.relative_to(src)}")
    length = row.get("length")
    if length is not None and int(length) != n:  # type: ignore[call-overload]
        raise fail(f"length is {length} but {path.relative_to(src)} has {n} frames")
    try:
        state = _matrix(rows.column(STATE), layout.state_width)
        action = _matrix(rows.column(ACTION), len(layout.action_layout))
        boxes = {key: _matrix(rows.column(key), 6) for key in layout.boxes}
    except ValueError as exc:
        raise fail(f"a feature column has the wrong width: {exc}") from None
    state = state[:, list(layout.state_index)]
    ee_pose, gripper = state[:, :7], state[:, 7:8]
    if "timestamp" in rows.column_names:
        timestamps = rows.column("timestamp").to_numpy().astype(np.float64)
    else:
        timestamps = np.arange(n) / layout.fps
    timestamps = timestamps - timestamps[0]

    row_tasks = row.get("tasks")
    if isinstance(row_tasks, list) and row_tasks:
        text = str(row_tasks[0])
    elif "task_index" in rows.column_names:
        text = tasks.get(int(rows.column("task_index")[0].as_py()), "")
    else:
        text = ""
    seen_tasks.setdefault(text, None)
    task, target = _task_and_target(text, row)
    grasp = boxes.get("observation.grasp_box", np.zeros((n, 6)))
    pred = boxes.get("observation.grasp_box_pred")
    if pred is not None and not (pred[:, 5] > 0).any():
        pred = None  # the exporter's "no detector box" zeros
    prompt = boxes.get("observation.prompt_box")
    prompt_box = None
    if prompt is not None and (prompt[:, 5] > 0).any():
        if not np.allclose(prompt, prompt[0]):
            raise fail("observation.prompt_box changes within the episode; an episode has "
                       "one prompt box")
        prompt_box = tuple(float(v) for v in prompt[0])
    source = row.get("source")
    success = row.get("success")
    try:
        meta = EpisodeMeta(
            task=task, target=target, robot=layout.robot,
            source=str(source) if source in schema.SOURCES else "teleop",
            fps=layout.fps,
            class_names=_class_names(task, target, [b for b in (grasp, pred, prompt)
                                                    if b is not None]),
            action_layout=layout.action_layout, joint_names=("unrecorded",),
            object_names=(target,), prompt_box=prompt_box)
    except ConfigError as exc:
        raise fail(str(exc)) from None
    cams = {cam: CameraInfo(cam, w, h, np.zeros((3, 3)))
            for cam, (_, w, h) in layout.cameras.items()}
    streams = {}
    for cam, (key, _w, _h) in layout.cameras.items():
        try:
            c, f = int(row[f"videos/{key}/chunk_index"]), int(row[f"videos/{key}/file_index"])
            start = float(row[f"videos/{key}/from_timestamp"])  # type: ignore[arg-type]
        except (KeyError, TypeError, ValueError):
            raise fail(f"the episode row has no videos/{key}/... span") from None
        video = src / layout.video_path.format(video_key=key, chunk_index=c, file_index=f)
        streams[cam] = decoders[cam].episode(video, start, n)
    identity = np.eye(4)
    poses = np.asarray([IDENTITY_POSE])
    try:
        with EpisodeWriter(tmp, meta, cams, predictions=pred is not None) as writer:
            for t in range(n):
                images = {}
                for cam, (key, w, h) in layout.cameras.items():
                    rgb = next(streams[cam])
                    if rgb.shape != (h, w, 3):
                        raise fail(f"{key}: frame {t} is {rgb.shape[1]}x{rgb.shape[0]}, the "
                                   f"feature says {w}x{h}")
                    images[cam] = rgb
                writer.add_step(
                    images=images, extrinsics={cam: identity for cam in cams},
                    qpos=np.zeros(1), ee_pose=ee_pose[t], gripper=gripper[t],
                    grasp_box=grasp[t], object_boxes=grasp[t][None], object_poses=poses,
                    action=action[t], timestamp=float(timestamps[t]),
                    grasp_box_pred=None if pred is None else pred[t])
            saved = writer.save(
                True if success is None else bool(success),
                {"lerobot_task": text, "lerobot_episode_index": index,
                 "unrecorded": UNRECORDED})
    except LeRobotImportError:
        raise
    except EpisodeError as exc:
        raise fail(exc.reason) from None
    for s in streams.values():
        s.close()
    name = _file_name(row, task, index, tmp)
    if name != saved.name:
        os.rename(saved, tmp / name)
    return n

