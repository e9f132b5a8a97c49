"""The graspable objects of the three tasks, built from MuJoCo primitives.

Every object has its frame at the centre of its footprint on the table, z up, and declares
its *grasp region*: an axis-aligned box in that frame covering the part the gripper must
hold (the handle of a mug, the wall of a plastic cup, the body for a diameter grasp). The
same region drives the ground-truth grasp box (projected into the front camera), the grasp
classifier (both pads must touch the object inside it) and the scripted expert (it aims at
the region's centre). The gripper closes along the base frame's y axis.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import mujoco
import numpy as np

from robograsp.geometry import FloatArray

BOX = mujoco.mjtGeom.mjGEOM_BOX
CYLINDER = mujoco.mjtGeom.mjGEOM_CYLINDER

GRASP_STRATEGIES = ("diameter", "handle", "wall")
_WALL_SEGMENTS = 20


@dataclass(frozen=True)
class GraspRegion:
    """An axis-aligned box in the object frame: centre and half sizes [m]."""

    center: tuple[float, float, float]
    half: tuple[float, float, float]

    def corners(self) -> FloatArray:
        """(8, 3) corners in the object frame."""
        c, h = np.asarray(self.center), np.asarray(self.half)
        signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
        return c + signs * h

    def contains(self, point: FloatArray, margin: float = 0.0) -> bool:
        """Whether an object-frame point lies inside the box grown by `margin` [m]."""
        d = np.abs(np.asarray(point) - np.asarray(self.center))
        return bool(np.all(d <= np.asarray(self.half) + margin))


@dataclass(frozen=True)
class ObjectSpec:
    """One graspable object.

    name: also its grasp-box class name.
    strategy: how it must be grasped, one of GRASP_STRATEGIES.
    region: the grasp region (object frame).
    grasp_width: object thickness between the pads at the grasp [m]; the expert opens to
        this plus a margin before it descends.
    height: overall height [m], for approach clearance.
    parts: (type, size, pos, rgba) primitive geoms in the object frame.
    """

    name: str
    strategy: str
    region: GraspRegion
    grasp_width: float
    height: float
    mass: float
    parts: tuple[tuple[int, tuple[float, ...], tuple[float, float, float], tuple[float, ...]], ...]
    quats: tuple[tuple[float, float, float, float], ...] = field(default=())

    def add_to(self, world: mujoco.MjsBody, pos: FloatArray, yaw: float = 0.0) -> mujoco.MjsBody:
        """Add this object as a free body named `name` to a spec's worldbody at `pos`,
        turned by `yaw` [rad] about z."""
        body = world.add_body(name=self.name, pos=list(pos),
                              quat=[math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])
        body.add_freejoint(name=f"{self.name}_free")
        n = len(self.parts)
        geom_mass = self.mass / n
        for i, (gtype, size, gpos, rgba) in enumerate(self.parts):
            quat = self.quats[i] if self.quats else (1.0, 0.0, 0.0, 0.0)
            body.add_geom(
                name=f"{self.name}_g{i}", type=gtype, size=list(size) + [0.0] * (3 - len(size)),
                pos=list(gpos), quat=list(quat), rgba=list(rgba), mass=geom_mass,
                condim=4, friction=[1.2, 0.02, 0.001], solref=[0.004, 1.0],
            )
        return body


def block(name: str, side: float, rgba: tuple[float, ...]) -> ObjectSpec:
    """A cube grasped across its body."""
    h = side / 2
    return ObjectSpec(
        name=name, strategy="diameter",
        region=GraspRegion((0.0, 0.0, h), (h, h, h)),
        grasp_width=side, height=side, mass=0.12 * (side / 0.05) ** 3,
        parts=((BOX, (h, h, h), (0.0, 0.0, h), rgba),),
    )


def cylinder(name: str, radius: float, height: float, rgba: tuple[float, ...]) -> ObjectSpec:
    """A solid cylinder standing on its end, grasped across its diameter."""
    h = height / 2
    return ObjectSpec(
        name=name, strategy="diameter",
        region=GraspRegion((0.0, 0.0, h), (radius, radius, h)),
        grasp_width=2 * radius, height=height, mass=0.1,
        parts=((CYLINDER, (radius, h), (0.0, 0.0, h), rgba),),
    )


def goods_box(name: str, size_xyz: tuple[float, float, float], rgba: tuple[float, ...],
              mass: float) -> ObjectSpec:
    """A retail pack (rectangular) grasped across its width (y)."""
    hx, hy, hz = (s / 2 for s in size_xyz)
    return ObjectSpec(
        name=name, strategy="diameter",
        region=GraspRegion((0.0, 0.0, hz), (hx, hy, hz)),
        grasp_width=size_xyz[1], height=size_xyz[2], mass=mass,
        parts=((BOX, (hx, hy, hz), (0.0, 0.0, hz), rgba),),
    )


def _cup_parts(radius: float, height: float, wall: float, rgba: tuple[float, ...]):
    """A hollow cylinder: a floor disc and wall segments, one of them facing -y."""
    parts = [(CYLINDER, (radius, 0.004), (0.0, 0.0, 0.004), rgba)]
    quats = [(1.0, 0.0, 0.0, 0.0)]
    seg_half = math.pi * radius / _WALL_SEGMENTS * 1.08  # slight overlap closes the seams
    r_mid = radius - wall / 2
    for k in range(_WALL_SEGMENTS):
        theta = 2 * math.pi * k / _WALL_SEGMENTS - math.pi / 2
        parts.append((BOX, (wall / 2, seg_half, height / 2),
                      (r_mid * math.cos(theta), r_mid * math.sin(theta), height / 2), rgba))
        quats.append((math.cos(theta / 2), 0.0, 0.0, math.sin(theta / 2)))
    return parts, quats


def mug(name: str, radius: float, height: float, rgba: tuple[float, ...]) -> ObjectSpec:
    """A mug with a C-shaped handle on +x, grasped by the handle's outer bar."""
    parts, quats = _cup_parts(radius, height, 0.007, rgba)
    t = 0.006  # half thickness of the handle along y
    reach = 0.032
    z_lo, z_hi = 0.22 * height, 0.82 * height
    bar_x = radius + reach - 0.005
    handle = [
        (BOX, (reach / 2, t, 0.005), (radius + reach / 2 - 0.002, 0.0, z_hi), rgba),
        (BOX, (reach / 2, t, 0.005), (radius + reach / 2 - 0.002, 0.0, z_lo), rgba),
        (BOX, (0.005, t, (z_hi - z_lo) / 2 + 0.005), (bar_x, 0.0, (z_hi + z_lo) / 2), rgba),
    ]
    parts += handle
    quats += [(1.0, 0.0, 0.0, 0.0)] * 3
    return ObjectSpec(
        name=name, strategy="handle",
        region=GraspRegion((bar_x, 0.0, (z_hi + z_lo) / 2), (0.012, 0.012, (z_hi - z_lo) / 2 + 0.006)),
        grasp_width=2 * t, height=height, mass=0.25,
        parts=tuple(parts), quats=tuple(quats),
    )


def wall_cup(name: str, radius: float, height: float, rgba: tuple[float, ...]) -> ObjectSpec:
    """A thin-walled cup grasped by its wall on -y: one finger inside, one outside."""
    wall = 0.004
    parts, quats = _cup_parts(radius, height, wall, rgba)
    return ObjectSpec(
        name=name, strategy="wall",
        region=GraspRegion((0.0, -radius + wall / 2, 0.7 * height), (0.014, 0.012, 0.3 * height)),
        grasp_width=wall, height=height, mass=0.06,
        parts=tuple(parts), quats=tuple(quats),
    )


def diameter_cup(name: str, radius: float, height: float, rgba: tuple[float, ...]) -> ObjectSpec:
    """A cup grasped across its diameter."""
    parts, quats = _cup_parts(radius, height, 0.004, rgba)
    return ObjectSpec(
        name=name, strategy="diameter",
        region=GraspRegion((0.0, 0.0, 0.6 * height), (radius, radius, 0.4 * height)),
        grasp_width=2 * radius, height=height, mass=0.05,
        parts=tuple(parts), quats=tuple(quats),
    )
