"""The fleet as Foxglove messages: a world state in, Foxglove's own schemas out.

Pure: numpy and foxglove-sdk's message types, nothing of the model, the mesh or the
nodes. A `SceneState` is what a view of one tick needs (positions, altitude, who serves
whom, the ranges); `messages(state)` turns it into one message per topic:

    /scene        foxglove.SceneUpdate: each UAV a sphere at its altitude with its label,
                  its coverage radius and its communication range as discs on the
                  ground, the area's border
    /users        foxglove.PointCloud: the users on the ground, each in the colour of the
                  UAV serving it, grey when not connected (fields x, y, z, red, green,
                  blue, alpha)
    /tf           foxglove.FrameTransforms: world -> uav_j at each UAV's position
    /fleet        JSON: episode, tick, users, connected, cdr, bits, energy_j,
                  ee_bits_per_joule of the step (Foxglove's Plot panel: /fleet.cdr)
    /uavs         JSON: {"uavs": [{uav, x, y, connected, energy_j, bits, battery_j}, ...]}
                  (Plot: /uavs.uavs[0].connected; Table panel: /uavs.uavs)

Coordinates are the world's: metres east (x) and north (y) of the area's corner, z up;
the fixed frame is ``world``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from foxglove.messages import (
    Color,
    CylinderPrimitive,
    FrameTransform,
    FrameTransforms,
    LinePrimitive,
    LinePrimitiveLineType,
    PackedElementField,
    PackedElementFieldNumericType,
    Point3,
    PointCloud,
    Pose,
    Quaternion,
    SceneEntity,
    SceneUpdate,
    SpherePrimitive,
    TextPrimitive,
    Timestamp,
    Vector3,
)

FRAME = "world"
PALETTE = np.array([
    (31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189),
    (140, 86, 75), (227, 119, 194), (188, 189, 34), (23, 190, 207), (255, 187, 120),
], dtype=np.uint8)
"""One colour per UAV (cycled): the scene, the users cloud and the env's top view."""
GREY = (160, 160, 160)
UAV_RADIUS = 25.0
"""Drawn size of a UAV, metres (the area is kilometres wide)."""

TOPICS = ("/scene", "/users", "/tf", "/fleet", "/uavs")

_POINT = np.dtype([("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("red", "u1"), ("green", "u1"),
                   ("blue", "u1"), ("alpha", "u1")])
_F32, _U8 = PackedElementFieldNumericType.Float32, PackedElementFieldNumericType.Uint8
_FIELDS = [PackedElementField(name=n, offset=_POINT.fields[n][1], type=_F32 if n in "xyz" else _U8)
           for n in _POINT.names]


@dataclass(frozen=True)
class SceneState:
    """One tick of the world, as a view needs it."""

    episode: int
    tick: int
    uav_xy: np.ndarray
    """(n, 2) metres."""
    altitude: float
    connected: np.ndarray
    """(n,) C_j."""
    energy: np.ndarray
    """(n,) J spent in the step."""
    bits: np.ndarray
    """(n,) bits delivered in the step."""
    battery: np.ndarray
    """(n,) J left."""
    users_xy: np.ndarray
    """(m, 2) metres."""
    serving: np.ndarray | None
    """(m,) the UAV serving each user, -1 when not connected; None: not known."""
    comm_range: float
    coverage_radius: float
    width: float
    height: float


def colour(j: int, alpha: float = 1.0) -> Color:
    r, g, b = PALETTE[j % len(PALETTE)] / 255.0
    return Color(r=float(r), g=float(g), b=float(b), a=alpha)


def _stamp(time_ns: int) -> Timestamp:
    return Timestamp(sec=time_ns // 1_000_000_000, nsec=time_ns % 1_000_000_000)


def _disc(x: float, y: float, z: float, radius: float, c: Color) -> CylinderPrimitive:
    return CylinderPrimitive(pose=Pose(position=Vector3(x=x, y=y, z=z),
                                       orientation=Quaternion(w=1.0)),
                             size=Vector3(x=2 * radius, y=2 * radius, z=0.5),
                             bottom_scale=1.0, top_scale=1.0, color=c)


def scene_update(s: SceneState, time_ns: int) -> SceneUpdate:
    """Every UAV and the area's border (entities replaced by id at every update)."""
    stamp = _stamp(time_ns)
    entities = []
    for j, (x, y) in enumerate(np.asarray(s.uav_xy, dtype=float)):
        alive = s.battery[j] > 0
        entities.append(SceneEntity(
            timestamp=stamp, frame_id=FRAME, id=f"uav_{j}",
            spheres=[SpherePrimitive(
                pose=Pose(position=Vector3(x=x, y=y, z=s.altitude),
                          orientation=Quaternion(w=1.0)),
                size=Vector3(x=2 * UAV_RADIUS, y=2 * UAV_RADIUS, z=UAV_RADIUS),
                color=colour(j) if alive else Color(r=0.3, g=0.3, b=0.3, a=1.0))],
            cylinders=[_disc(x, y, 0.5, s.coverage_radius, colour(j, 0.18)),
                       _disc(x, y, 0.0, s.comm_range, colour(j, 0.05))],
            texts=[TextPrimitive(
                pose=Pose(position=Vector3(x=x, y=y, z=s.altitude + 2 * UAV_RADIUS),
                          orientation=Quaternion(w=1.0)),
                billboard=True, font_size=14.0, scale_invariant=True,
                color=Color(r=0.0, g=0.0, b=0.0, a=1.0),
                text=f"uav_{j} C={int(s.connected[j])}")],
        ))
    w, h = float(s.width), float(s.height)
    entities.append(SceneEntity(
        timestamp=stamp, frame_id=FRAME, id="area",
        lines=[LinePrimitive(
            type=LinePrimitiveLineType.LineLoop, pose=Pose(orientation=Quaternion(w=1.0)),
            thickness=2.0, scale_invariant=True, color=Color(r=0.2, g=0.2, b=0.2, a=1.0),
            points=[Point3(x=0.0, y=0.0, z=0.0), Point3(x=w, y=0.0, z=0.0),
                    Point3(x=w, y=h, z=0.0), Point3(x=0.0, y=h, z=0.0)])],
    ))
    return SceneUpdate(entities=entities)


def users_cloud(s: SceneState, time_ns: int) -> PointCloud:
    """The users as points coloured by their serving UAV (grey: not connected)."""
    xy = np.asarray(s.users_xy, dtype=np.float32).reshape(-1, 2)
    pts = np.zeros(len(xy), dtype=_POINT)
    pts["x"], pts["y"] = xy[:, 0], xy[:, 1]
    rgb = np.tile(np.array(GREY, np.uint8), (len(xy), 1))
    if s.serving is not None and len(s.serving) == len(xy):
        ok = s.serving >= 0
        rgb[ok] = PALETTE[s.serving[ok] % len(PALETTE)]
    pts["red"], pts["green"], pts["blue"], pts["alpha"] = rgb[:, 0], rgb[:, 1], rgb[:, 2], 255
    return PointCloud(timestamp=_stamp(time_ns), frame_id=FRAME,
                      pose=Pose(orientation=Quaternion(w=1.0)), point_stride=_POINT.itemsize,
                      fields=_FIELDS, data=pts.tobytes())


def transforms(s: SceneState, time_ns: int) -> FrameTransforms:
    """world -> uav_j, each at its UAV's position and altitude."""
    stamp = _stamp(time_ns)
    return FrameTransforms(transforms=[
        FrameTransform(timestamp=stamp, parent_frame_id=FRAME, child_frame_id=f"uav_{j}",
                       translation=Vector3(x=float(x), y=float(y), z=float(s.altitude)),
                       rotation=Quaternion(w=1.0))
        for j, (x, y) in enumerate(np.asarray(s.uav_xy, dtype=float))])


def fleet_metrics(s: SceneState) -> dict[str, Any]:
    """The step's fleet numbers (one JSON message)."""
    users = len(np.asarray(s.users_xy).reshape(-1, 2))
    connected = int(np.sum(s.connected))
    energy, bits = float(np.sum(s.energy)), float(np.sum(s.bits))
    return {"episode": int(s.episode), "tick": int(s.tick), "users": users,
            "connected": connected, "cdr": connected / users if users else 0.0,
            "bits": bits, "energy_j": energy,
            "ee_bits_per_joule": bits / energy if energy > 0 else 0.0}


def uav_metrics(s: SceneState) -> dict[str, Any]:
    """Every UAV's numbers of the step, a row each (one JSON message)."""
    return {"episode": int(s.episode), "tick": int(s.tick), "uavs": [
        {"uav": j, "x": float(s.uav_xy[j, 0]), "y": float(s.uav_xy[j, 1]),
         "connected": int(s.connected[j]), "energy_j": float(s.energy[j]),
         "bits": float(s.bits[j]), "battery_j": float(s.battery[j])}
        for j in range(len(s.uav_xy))]}


FLEET_SCHEMA = {
    "title": "zuav.Fleet", "type": "object",
    "properties": {k: {"type": t} for k, t in (
        ("episode", "integer"), ("tick", "integer"), ("users", "integer"),
        ("connected", "integer"), ("cdr", "number"), ("bits", "number"),
        ("energy_j", "number"), ("ee_bits_per_joule", "number"))}}
UAVS_SCHEMA = {
    "title": "zuav.Uavs", "type": "object",
    "properties": {"episode": {"type": "integer"}, "tick": {"type": "integer"},
                   "uavs": {"type": "array", "items": {"type": "object", "properties": {
                       k: {"type": t} for k, t in (
                           ("uav", "integer"), ("x", "number"), ("y", "number"),
                           ("connected", "integer"), ("energy_j", "number"),
                           ("bits", "number"), ("battery_j", "number"))}}}}}
