"""The twin in the dashboard's 3D view: MJCF geoms as viser meshes, one frame per body.

Meshes are sent once; each update only moves the body frames that moved (position +
quaternion), batched in one viser message flush, so 30 Hz costs a few kB/s per client.
"""

from __future__ import annotations

import mujoco
import numpy as np
import trimesh
import viser

ROOT = "/twin"
MOVE_EPS = 1e-5  # [m] and quaternion units: below this a body has not moved


def _geom_mesh(gtype: int, size: np.ndarray) -> trimesh.Trimesh | None:
    if gtype == mujoco.mjtGeom.mjGEOM_BOX:
        return trimesh.creation.box(extents=2 * size[:3])
    if gtype == mujoco.mjtGeom.mjGEOM_CYLINDER:
        return trimesh.creation.cylinder(radius=size[0], height=2 * size[1], sections=24)
    if gtype == mujoco.mjtGeom.mjGEOM_CAPSULE:
        return trimesh.creation.capsule(height=2 * size[1], radius=size[0], count=[12, 12])
    if gtype == mujoco.mjtGeom.mjGEOM_SPHERE:
        return trimesh.creation.icosphere(subdivisions=2, radius=size[0])
    if gtype == mujoco.mjtGeom.mjGEOM_ELLIPSOID:
        mesh = trimesh.creation.icosphere(subdivisions=2, radius=1.0)
        mesh.apply_scale(size[:3])
        return mesh
    return None  # planes are drawn as the table; meshes are out of scope for primitives


class TwinSceneView:
    """Draws one MuJoCo model and moves its bodies from an MjData."""

    def __init__(self, server: viser.ViserServer, model: mujoco.MjModel) -> None:
        self.server = server
        self.model = model
        self._frames: dict[int, viser.FrameHandle] = {}
        self._sent: np.ndarray | None = None  # (bodies, 7) poses last sent, _frames order
        self._draw()
        self._bodies = list(self._frames)  # row order of read() and send()
        self._frame_rows = list(self._frames.values())

    def _draw(self) -> None:
        m = self.model
        scene = self.server.scene
        scene.add_box(f"{ROOT}/table", dimensions=(1.4, 1.2, 0.02), color=(150, 140, 125),
                      position=(0.3, 0.0, -0.0101))
        for g in range(m.ngeom):
            if m.geom_group[g] >= 3 or m.geom_rgba[g, 3] < 0.05:
                continue
            mesh = _geom_mesh(int(m.geom_type[g]), m.geom_size[g])
            if mesh is None:
                continue
            body = int(m.geom_bodyid[g])
            if body not in self._frames:
                self._frames[body] = scene.add_frame(f"{ROOT}/b{body}", show_axes=False)
            rgba = m.geom_rgba[g]
            scene.add_mesh_simple(
                f"{ROOT}/b{body}/g{g}", vertices=mesh.vertices.astype(np.float32),
                faces=mesh.faces.astype(np.uint32),
                color=tuple(int(255 * c) for c in rgba[:3]),
                opacity=float(rgba[3]) if rgba[3] < 1 else None,
                position=tuple(m.geom_pos[g]), wxyz=tuple(m.geom_quat[g]),
            )

    def read(self, data: mujoco.MjData) -> np.ndarray:
        """(bodies, 7) position + quaternion of every drawn body: a copy, so take it with
        the twin's lock held and `send` it after letting go."""
        return np.hstack([data.xpos[self._bodies], data.xquat[self._bodies]])

    def send(self, poses: np.ndarray) -> None:
        """Move the bodies that moved since the last send (every message goes to every
        connected tab, and most of the scene is still: the table, objects at rest, the arm
        while it holds). Costs Python time per tab, so never under the twin's lock."""
        moved = (np.ones(len(poses), bool) if self._sent is None
                 else np.abs(poses - self._sent).max(axis=1) > MOVE_EPS)
        if not moved.any():
            return
        with self.server.atomic():
            for k in np.flatnonzero(moved):
                self._frame_rows[k].position = poses[k, :3]
                self._frame_rows[k].wxyz = poses[k, 3:]
        if self._sent is None:
            self._sent = poses
        else:  # only what was sent: a slow drift below MOVE_EPS a frame still adds up
            self._sent[moved] = poses[moved]

    def update(self, data: mujoco.MjData) -> None:
        """read + send, for a caller that owns `data` alone."""
        self.send(self.read(data))

    def remove(self) -> None:
        for frame in self._frames.values():
            frame.remove()
        self.server.scene.add_frame(ROOT, show_axes=False).remove()
        self._frames.clear()
        self._bodies, self._frame_rows = [], []
        self._sent = None


def add_workspace_box(server: viser.ViserServer, lo: tuple[float, float, float],
                      hi: tuple[float, float, float]) -> None:
    """The safety filter's workspace as a wireframe box."""
    x0, y0, z0 = lo
    x1, y1, z1 = hi
    corners = np.array([[x, y, z] for x in (x0, x1) for y in (y0, y1) for z in (z0, z1)])
    edges = [(0, 1), (2, 3), (4, 5), (6, 7), (0, 2), (1, 3), (4, 6), (5, 7),
             (0, 4), (1, 5), (2, 6), (3, 7)]
    points = np.stack([corners[[a, b]] for a, b in edges]).astype(np.float32)
    server.scene.add_line_segments("/workspace", points=points, colors=(255, 170, 0),
                                   thickness=0.003)
