"""The labelling page (`robograsp detector label-ui`, loopback, no token) under the same
browser rules: a foreign page cannot write or erase labels, nor read frames under a
rebinding name; the page's own same-origin JSON writes still land."""

from __future__ import annotations

import json
from pathlib import Path

import aiohttp
import pytest

from robograsp.collect import CollectConfig, collect
from robograsp.detection.label_ui import HOST, LabelSession, LabelUIConfig, make_app
from robograsp.errors import ConfigError
from teleop_app.server.background import BackgroundServer
from tests.teleop_app.conftest import free_port, run_async


async def _call(method: str, url: str, headers: dict[str, str],
                body: object | None = None) -> int:
    data = json.dumps(body).encode() if body is not None else None
    async with aiohttp.ClientSession() as s:
        async with s.request(method, url, headers=headers, data=data) as r:
            return r.status


def test_label_writes_need_the_page_s_own_origin_and_json(tmp_path: Path) -> None:
    collect(CollectConfig(task="pick_big", episodes=1, out=tmp_path / "eps", seed=5),
            progress=False)
    out = tmp_path / "yolo"
    session = LabelSession(LabelUIConfig(dirs=(tmp_path / "eps",), out=out, frames=2))
    port = free_port()
    server = BackgroundServer("label-ui-test", lambda: make_app(session), HOST, port)
    server.start()
    base = f"http://127.0.0.1:{port}"
    box = {"boxes": [[0, 0.5, 0.5, 0.2, 0.2]]}
    try:
        before = sorted(p.relative_to(out) for p in out.rglob("*") if p.is_file())
        attacks = [
            {"Content-Type": "text/plain", "Origin": "http://evil.example"},
            {"Content-Type": "text/plain"},  # a no-cors fetch with its Origin stripped
            {"Content-Type": "application/json", "Origin": "http://evil.example"},
            {"Content-Type": "application/json", "Origin": f"http://localhost:{free_port()}"},
            {"Content-Type": "application/json", "Host": "attacker.example"},
        ]
        for headers in attacks:
            assert run_async(_call("PUT", f"{base}/api/labels/0", headers, box)) == 403
            assert run_async(_call("PUT", f"{base}/api/labels/1", headers,
                                   {"skip": True})) == 403
        for path in ("/", "/api/state", "/api/frame/0.jpg"):
            assert run_async(_call("GET", base + path, {"Host": "attacker.example"})) == 403
        after = sorted(p.relative_to(out) for p in out.rglob("*") if p.is_file())
        assert after == before, "a refused request changed the labels on disk"
        own = {"Content-Type": "application/json", "Origin": base}
        assert run_async(_call("PUT", f"{base}/api/labels/0", own, box)) == 200
        assert session.boxes(0) == [pytest.approx(b) for b in box["boxes"]]
    finally:
        server.stop()


async def _put_raw(url: str, origin: str, raw: str) -> tuple[int, str]:
    headers = {"Content-Type": "application/json", "Origin": origin}
    async with aiohttp.ClientSession() as s:
        async with s.put(url, headers=headers, data=raw.encode()) as r:
            return r.status, await r.text()


@pytest.mark.parametrize("obb", [False, True], ids=["axis-aligned", "oriented"])
def test_malformed_boxes_from_the_page_are_refused_and_write_nothing(
        tmp_path: Path, obb: bool) -> None:
    """What a buggy or hostile same-origin script could send, as raw JSON over the real
    server: each is answered 400 with a reason and leaves the dataset as it was. A label
    file Ultralytics cannot read would be dropped from training without a word."""
    collect(CollectConfig(task="pick_big", episodes=1, out=tmp_path / "eps", seed=5),
            progress=False)
    out = tmp_path / "yolo"
    session = LabelSession(LabelUIConfig(dirs=(tmp_path / "eps",), out=out, frames=2,
                                         obb=obb))
    port = free_port()
    server = BackgroundServer("label-ui-test", lambda: make_app(session), HOST, port)
    server.start()
    base = f"http://127.0.0.1:{port}"
    good = ([0, 0.4, 0.4, 0.6, 0.4, 0.6, 0.6, 0.4, 0.6] if obb else [0, 0.5, 0.5, 0.2, 0.2])
    other_kind = [0, 0.5, 0.5, 0.2, 0.2] if obb else [0, 0.4, 0.4, 0.6, 0.4, 0.6, 0.6, 0.4, 0.6]
    n = len(good)
    bad = [
        json.dumps({"boxes": [other_kind]}),               # the other dataset's box form
        json.dumps({"boxes": [good + [0.5]]}),             # one number too many
        json.dumps({"boxes": [good[:-1]]}),                # one too few
        json.dumps({"boxes": [[7] + good[1:]]}),           # no such class
        json.dumps({"boxes": [[-1] + good[1:]]}),
        json.dumps({"boxes": [[0.5] + good[1:]]}),         # a class between two
        json.dumps({"boxes": [[True] + good[1:]]}),        # JSON true is not class 1
        json.dumps({"boxes": [["0"] + good[1:]]}),         # a string
        json.dumps({"boxes": [[0, [0.5]] + good[2:]]}),    # a nested list
        json.dumps({"boxes": [[0, 1.5] + good[2:]]}),      # off the image
        json.dumps({"boxes": [[0, -0.1] + good[2:]]}),
        '{"boxes": [[0, NaN' + ", 0.5" * (n - 2) + "]]}",  # Python's json reads NaN ...
        '{"boxes": [[0, Infinity' + ", 0.5" * (n - 2) + "]]}",  # ... and Infinity
        '{"boxes": [[Infinity' + ", 0.5" * (n - 1) + "]]}",    # as a class: int() overflows
        '{"boxes": [[NaN' + ", 0.5" * (n - 1) + "]]}",
        '{"boxes": [[1e400' + ", 0.5" * (n - 1) + "]]}",       # read as infinity
        json.dumps({"boxes": [[0] + [0.5] * (n - 1) if obb  # no area: a click, not a drag
                              else [0, 0.5, 0.5, 0.0, 0.2]]}),
        json.dumps({"boxes": {"0": good}}),                # not a list
        json.dumps({"boxes": "0 0.5 0.5 0.2 0.2"}),
        json.dumps([good]),                                # not an object
        "{not json",
    ]
    if obb:  # four corners on one line: no area
        bad.append(json.dumps({"boxes": [[0, 0.1, 0.1, 0.2, 0.2, 0.3, 0.3, 0.4, 0.4]]}))
    try:
        for raw in bad:
            status, text = run_async(_put_raw(f"{base}/api/labels/0", base, raw))
            assert status == 400 and "error" in text, (raw, status, text)
        assert not list((out / "labels").rglob("*.txt")), "a refused box was written"
        status, _ = run_async(_put_raw(f"{base}/api/labels/0", base,
                                       json.dumps({"boxes": [good]})))
        assert status == 200 and session.boxes(0) == [pytest.approx(good)]
    finally:
        server.stop()


def test_a_dataset_folder_keeps_one_kind_of_box(tmp_path: Path) -> None:
    """Reopening a folder of axis-aligned labels with --obb (or the reverse) is refused,
    naming the folder's data.yaml: `detector train` reads every label file one way."""
    collect(CollectConfig(task="pick_big", episodes=1, out=tmp_path / "eps", seed=5),
            progress=False)
    for first, second in ((False, True), (True, False)):
        out = tmp_path / f"yolo_{first}"
        LabelSession(LabelUIConfig(dirs=(tmp_path / "eps",), out=out, frames=2, obb=first))
        with pytest.raises(ConfigError, match=r"data\.yaml: this folder holds"):
            LabelSession(LabelUIConfig(dirs=(tmp_path / "eps",), out=out, frames=2,
                                       obb=second))
        LabelSession(LabelUIConfig(dirs=(tmp_path / "eps",), out=out, frames=2, obb=first))
