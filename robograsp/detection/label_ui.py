"""`robograsp detector label-ui`: label grasp boxes by hand, for recorded real episodes.

A small page (web/label.html) on 127.0.0.1 steps through frames sampled like `detector
export` (evenly, split by episode): drag a box over the grasp region, pick the class with
a digit key, Enter saves and moves on. Labels land in the same Ultralytics layout that
`detector train` reads, one file per frame, written when saved, so stopping at any point
keeps everything labelled so far; restarting resumes from the files on disk.

With `obb` (`--obb`) the boxes are oriented: a dragged box can be turned ([ and ] on the
page) and is saved as its four corners, `class x1 y1 x2 y2 x3 y3 x4 y4` normalised, the
format `detector export --obb` writes and `detector train` builds an OBB model from
(data.yaml says `boxes: obb`). One dataset folder holds one kind of box: a restart with
the other kind is refused, since a training run reads every label file the same way.

It listens on loopback only: labelling is local work and needs no token. A page on
another site, open in the same browser, must not read the frames or write labels, so every
request passes robograsp/http_guard.py first (Host, Origin, fetch metadata; label writes
must be JSON).
"""

from __future__ import annotations

import asyncio
import json
import math
from dataclasses import dataclass
from pathlib import Path

import cv2
import yaml
from aiohttp import web

from robograsp.data.check import check_dataset
from robograsp.data.reader import EpisodeReader
from robograsp.detection.export import (
    FrameRef, class_names_for, sample_frames, write_data_yaml, write_frame,
)
from robograsp.errors import ConfigError
from robograsp.http_guard import HostRule, guard_middleware

WEB_DIR = Path(__file__).resolve().parents[2] / "web"
HOST = "127.0.0.1"


@dataclass(frozen=True)
class LabelUIConfig:
    dirs: tuple[Path, ...]
    out: Path
    frames: int = 500
    camera: str = "front"
    port: int = 8090
    seed: int = 0
    classes: tuple[str, ...] | None = None
    obb: bool = False


# Smallest box the page may save, as a share of the image's area: a click without a drag
# gives a zero-area box, which Ultralytics would drop from training without a word.
MIN_AREA = 1e-5


def _shoelace(corners: list[tuple[float, float]]) -> float:
    """Signed area of a polygon given in order around it."""
    return 0.5 * sum(x0 * y1 - x1 * y0
                     for (x0, y0), (x1, y1) in zip(corners, corners[1:] + corners[:1]))


def _parse_box(b: object, n_classes: int, obb: bool) -> tuple[float, ...]:
    """One box from the page, checked: `[class, cx, cy, w, h]`, or with `obb`
    `[class, x1, y1, ..., x4, y4]`, every coordinate normalised to [0, 1] (Ultralytics drops
    a label with any coordinate outside it, silently)."""
    size = 9 if obb else 5
    shape = "[class, x1, y1, x2, y2, x3, y3, x4, y4]" if obb else "[class, cx, cy, w, h]"
    if not isinstance(b, list) or len(b) != size or not all(
            isinstance(v, (int, float)) and not isinstance(v, bool) for v in b):
        raise ConfigError(f"each box is {shape} (numbers)")
    cls, *rest = (float(v) for v in b)
    if not all(math.isfinite(v) for v in (cls, *rest)):  # int(inf) would raise past 400
        raise ConfigError(f"each box is {shape} (finite numbers)")
    if int(cls) != cls or not 0 <= cls < n_classes:
        raise ConfigError(f"class {cls} out of range 0..{n_classes - 1}")
    if not all(0.0 <= v <= 1.0 for v in rest):
        raise ConfigError("box coordinates must be normalised to [0, 1]")
    if obb:
        corners = list(zip(rest[0::2], rest[1::2]))
        if abs(_shoelace(corners)) < MIN_AREA:
            raise ConfigError("an oriented box needs four corners around an area")
    elif rest[2] * rest[3] < MIN_AREA:
        raise ConfigError("box width and height must be > 0")
    return (int(cls), *rest)


class LabelSession:
    """The frames to label and what is on disk for each."""

    def __init__(self, cfg: LabelUIConfig) -> None:
        paths: list[Path] = []
        for d in cfg.dirs:
            paths += check_dataset(d, decode_images=False).good
        if not paths:
            raise ConfigError(f"no readable episodes in {', '.join(map(str, cfg.dirs))}")
        paths.sort()
        self.cfg = cfg
        self.names = cfg.classes or class_names_for(paths)
        self.refs: list[FrameRef] = sample_frames(paths, cfg.frames, 0.2, cfg.seed)
        self._refuse_other_box_kind(cfg)
        self.data_yaml = write_data_yaml(cfg.out, self.names, cfg.obb)
        skipped = cfg.out / "skipped.json"
        self._skipped_file = skipped
        self.skipped: set[str] = set(json.loads(skipped.read_text())) if skipped.is_file() else set()

    @staticmethod
    def _refuse_other_box_kind(cfg: LabelUIConfig) -> None:
        data = cfg.out / "data.yaml"
        if not data.is_file():
            return
        try:
            spec = yaml.safe_load(data.read_text()) or {}
        except yaml.YAMLError as exc:
            raise ConfigError(f"{data}: not YAML ({exc})") from exc
        was_obb = isinstance(spec, dict) and spec.get("boxes") == "obb"
        if was_obb != cfg.obb:
            kinds = ("axis-aligned", "oriented (--obb)")
            raise ConfigError(
                f"{data}: this folder holds {kinds[was_obb]} labels; label it "
                f"{'with' if was_obb else 'without'} --obb, or choose another --out")

    def _label_path(self, ref: FrameRef) -> Path:
        return self.cfg.out / "labels" / ref.split / f"{ref.stem}.txt"

    def image(self, i: int) -> bytes:
        ref = self.refs[i]
        with EpisodeReader(ref.episode) as r:
            if self.cfg.camera not in r.camera_names:
                raise ConfigError(f"{ref.episode}: no camera {self.cfg.camera!r}")
            rgb = r.image(self.cfg.camera, ref.step)
        ok, buf = cv2.imencode(".jpg", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
        return bytes(buf) if ok else b""

    def boxes(self, i: int) -> list[list[float]]:
        path = self._label_path(self.refs[i])
        if not path.is_file():
            return []
        return [[float(v) for v in line.split()] for line in path.read_text().splitlines()
                if line.strip()]

    def save(self, i: int, boxes: object) -> None:
        if not isinstance(boxes, list):
            raise ConfigError("boxes must be a list")
        parsed = [_parse_box(b, len(self.names), self.cfg.obb) for b in boxes]
        ref = self.refs[i]
        with EpisodeReader(ref.episode) as r:
            image = r.image(self.cfg.camera, ref.step)
        write_frame(self.cfg.out, ref, image, parsed)
        self.skipped.discard(ref.stem)
        self._write_skipped()

    def skip(self, i: int) -> None:
        ref = self.refs[i]
        for path in (self._label_path(ref),
                     self.cfg.out / "images" / ref.split / f"{ref.stem}.jpg"):
            path.unlink(missing_ok=True)
        self.skipped.add(ref.stem)
        self._write_skipped()

    def _write_skipped(self) -> None:
        self._skipped_file.write_text(json.dumps(sorted(self.skipped)))

    def state(self) -> dict[str, object]:
        frames = [{"stem": r.stem, "split": r.split,
                   "labelled": self._label_path(r).is_file(), "skipped": r.stem in self.skipped}
                  for r in self.refs]
        first_open = next((i for i, f in enumerate(frames)
                           if not f["labelled"] and not f["skipped"]), 0)
        return {"names": list(self.names), "frames": frames, "next": first_open,
                "data": str(self.data_yaml), "obb": self.cfg.obb}


def make_app(session: LabelSession) -> web.Application:
    def index_of(request: web.Request) -> int:
        i = int(request.match_info["i"])
        if not 0 <= i < len(session.refs):
            raise web.HTTPNotFound(text=f"frame {i} out of range")
        return i

    async def page(_: web.Request) -> web.StreamResponse:
        return web.FileResponse(WEB_DIR / "label.html")

    async def state(_: web.Request) -> web.Response:
        return web.json_response(session.state())

    async def image(request: web.Request) -> web.Response:
        return web.Response(body=session.image(index_of(request)), content_type="image/jpeg")

    async def get_labels(request: web.Request) -> web.Response:
        return web.json_response({"boxes": session.boxes(index_of(request))})

    async def put_labels(request: web.Request) -> web.Response:
        i = index_of(request)
        try:
            body = await request.json()
            if body.get("skip"):
                session.skip(i)
            else:
                session.save(i, body.get("boxes", []))
        except (ConfigError, ValueError, TypeError, AttributeError) as exc:
            return web.json_response({"error": str(exc)}, status=400)
        return web.json_response({"ok": True})

    app = web.Application(middlewares=[guard_middleware(HostRule(HOST))])
    app.router.add_get("/", page)
    app.router.add_get("/api/state", state)
    app.router.add_get("/api/frame/{i}.jpg", image)
    app.router.add_get("/api/labels/{i}", get_labels)
    app.router.add_put("/api/labels/{i}", put_labels)
    app.router.add_static("/static/", WEB_DIR, show_index=False)
    return app


def serve(cfg: LabelUIConfig) -> None:
    """Run until Ctrl-C."""
    session = LabelSession(cfg)
    print(f"labelling {len(session.refs)} frames into {cfg.out}: http://{HOST}:{cfg.port}/",
          flush=True)
    web.run_app(make_app(session), host=HOST, port=cfg.port, print=None,
                loop=asyncio.new_event_loop())
