"""The jobs HTTP API, mounted on the app's API server (teleop_app/server/xr_server.py), so
the same token rule applies as for /api/status:

    POST   /api/jobs                 {"command": ["train", ...]} -> 201 {"id", "state"}
    GET    /api/jobs                 {"jobs": [job, ...]}  (newest first)
    GET    /api/jobs/{id}?lines=N    job + "log_tail" (last N log lines, default 40)
    GET    /api/jobs/{id}/metrics    {"step": [...], "loss": [...]} of a train job
    DELETE /api/jobs/{id}            cancel: the process and its children end -> job

Errors are JSON {"error": "..."}: 400 for a bad body, a command off the allow-list or an
argument refused (a path outside the data roots, a number out of bounds: commands.py),
404 for an unknown id, 429 when max_pending jobs are already queued or running.
"""

from __future__ import annotations

import asyncio
import json
from typing import Any

from aiohttp import web

from teleop_app.jobs.commands import JobError, UnknownJobError
from teleop_app.jobs.errors import QueueFullError
from teleop_app.jobs.manager import JobManager

MAX_BODY_BYTES = 256 * 1024


class JobsAPI:
    def __init__(self, manager: JobManager) -> None:
        self.manager = manager

    def register(self, app: web.Application) -> None:
        app.router.add_post("/api/jobs", self._submit)
        app.router.add_get("/api/jobs", self._list)
        app.router.add_get("/api/jobs/{id}", self._get)
        app.router.add_get("/api/jobs/{id}/metrics", self._metrics)
        app.router.add_delete("/api/jobs/{id}", self._cancel)

    async def _submit(self, request: web.Request) -> web.Response:
        if request.content_length is not None and request.content_length > MAX_BODY_BYTES:
            return _error(400, f"body over {MAX_BODY_BYTES} bytes")
        try:
            body = json.loads(await request.text())
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            return _error(400, f"body is not JSON: {exc}")
        if not isinstance(body, dict) or "command" not in body:
            return _error(400, 'body must be {"command": [<robograsp CLI arguments>]}')
        loop = asyncio.get_running_loop()
        try:
            job = await loop.run_in_executor(None, self.manager.submit, body["command"])
        except QueueFullError as exc:
            return _error(429, str(exc))
        except JobError as exc:
            return _error(400, str(exc))
        return web.json_response({"id": job.id, "state": job.state}, status=201)

    async def _list(self, request: web.Request) -> web.Response:
        return web.json_response({"jobs": [j.to_json() for j in self.manager.list()]})

    async def _get(self, request: web.Request) -> web.Response:
        try:
            lines = max(0, min(1000, int(request.query.get("lines", "40"))))
        except ValueError:
            return _error(400, "lines must be an integer")
        try:
            job = self.manager.get(request.match_info["id"])
            tail = self.manager.log_tail(job.id, lines)
        except UnknownJobError as exc:
            return _error(404, str(exc))
        return web.json_response({**job.to_json(), "log_tail": tail})

    async def _metrics(self, request: web.Request) -> web.Response:
        try:
            steps, losses = self.manager.loss_curve(request.match_info["id"])
        except UnknownJobError as exc:
            return _error(404, str(exc))
        return web.json_response({"step": steps, "loss": losses})

    async def _cancel(self, request: web.Request) -> web.Response:
        loop = asyncio.get_running_loop()
        try:
            job = await loop.run_in_executor(None, self.manager.cancel,
                                             request.match_info["id"])
        except UnknownJobError as exc:
            return _error(404, str(exc))
        return web.json_response(job.to_json())


def _error(status: int, message: str) -> web.Response:
    body: dict[str, Any] = {"error": message}
    return web.json_response(body, status=status)
