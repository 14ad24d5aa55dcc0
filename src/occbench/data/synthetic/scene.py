"""Procedural street scenes: a straight road with lanes, sidewalks, terrain, buildings, vehicles, trees,
poles, signs, pedestrians, bicycles, fences and barriers, as boxes and ellipsoids with yaw.

A scene is built in a world frame (x along the road, y left, z up, ground at ``z = 0``) by a
``numpy.random.Generator`` and is a pure function of that generator's state. Frame ``f`` of the
three-frame clip (``f = -1, 0, 1``) places moving objects at ``center + velocity * f * frame_dt``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum

import numpy as np
import torch


class Kind(IntEnum):
    """What the generator makes; each rig maps kinds to its dataset's class ids (``KIND_TO_CLASS``)."""

    ROAD = 0
    PARKING = 1
    SIDEWALK = 2
    TERRAIN = 3
    BUILDING = 4
    CAR = 5
    TRUCK = 6
    BUS = 7
    VEGETATION = 8
    TRUNK = 9
    POLE = 10
    TRAFFIC_SIGN = 11
    PERSON = 12
    BICYCLE = 13
    FENCE = 14
    BARRIER = 15
    TRAFFIC_CONE = 16


BOX, ELLIPSOID = 0, 1

# Kind -> train id. SemanticKITTI: 1 car, 2 bicycle, 4 truck, 5 other-vehicle, 6 person, 9 road, 10 parking,
# 11 sidewalk, 13 building, 14 fence, 15 vegetation, 16 trunk, 17 terrain, 18 pole, 19 traffic-sign
# (KITTI labels guard rails and barriers as fence; it has no cone class, so the mono rig makes no cones).
# Occ3D-nuScenes: 1 barrier, 2 bicycle, 3 bus, 4 car, 7 pedestrian, 8 traffic_cone, 10 truck,
# 11 driveable_surface (parking lots included), 13 sidewalk, 14 terrain, 15 manmade, 16 vegetation
# (trunks included).
KIND_TO_CLASS: dict[str, tuple[int, ...]] = {
    "mono": (9, 10, 11, 17, 13, 1, 4, 5, 15, 16, 18, 19, 6, 2, 14, 14, 255),
    "surround": (11, 11, 13, 14, 15, 4, 10, 3, 16, 16, 15, 15, 7, 2, 15, 1, 8),
}

_FACADES = np.array([[0.78, 0.72, 0.62], [0.62, 0.33, 0.25], [0.55, 0.55, 0.57], [0.85, 0.84, 0.80],
                     [0.48, 0.38, 0.30], [0.70, 0.62, 0.45], [0.40, 0.45, 0.50]])
_PAINTS = np.array([[0.90, 0.90, 0.90], [0.08, 0.08, 0.09], [0.60, 0.62, 0.65], [0.65, 0.08, 0.07],
                    [0.10, 0.22, 0.55], [0.35, 0.35, 0.37], [0.15, 0.35, 0.20], [0.80, 0.65, 0.20]])
_CLOTHES = np.array([[0.15, 0.15, 0.45], [0.6, 0.1, 0.1], [0.1, 0.1, 0.1], [0.8, 0.8, 0.75],
                     [0.2, 0.45, 0.25], [0.7, 0.55, 0.2]])


@dataclass
class Scene:
    """A generated scene (world frame, positions at frame 0).

    Attributes:
        shape: ``[N]`` int64, ``BOX`` or ``ELLIPSOID``.
        kind: ``[N]`` int64 ``Kind``.
        center: ``[N, 3]``; half: ``[N, 3]`` half extents (box) or radii (ellipsoid) in the object frame.
        yaw: ``[N]`` rotation about +z (object frame → world).
        velocity: ``[N, 3]`` m/s in the world frame.
        color: ``[N, 3]`` albedo in 0..1.
        params: ``[N, 3]`` texture parameters (noise offset, pattern period, ...).
        ground: ``[N]`` bool, raised ground strips (sidewalks), labelled as ground rather than volume.
        strip_edges: ``[S + 1]`` increasing world y of the ground strips; strip_kind / strip_height ``[S]``;
            ground outside the strips is terrain at height 0.
        lane_lines: ``[L, 2]`` (world y, dashed flag) of the painted lane lines.
        ego_xyz: ``[3, 3]`` ego origin in the world at frames −1, 0, 1; ego_yaw ``[3]``.
        road_color: ``[3]`` asphalt albedo.
        frame_dt: seconds between frames.
    """

    shape: torch.Tensor
    kind: torch.Tensor
    center: torch.Tensor
    half: torch.Tensor
    yaw: torch.Tensor
    velocity: torch.Tensor
    color: torch.Tensor
    params: torch.Tensor
    ground: torch.Tensor
    strip_edges: torch.Tensor
    strip_kind: torch.Tensor
    strip_height: torch.Tensor
    lane_lines: torch.Tensor
    ego_xyz: torch.Tensor
    ego_yaw: torch.Tensor
    road_color: torch.Tensor
    frame_dt: float

    @property
    def num_primitives(self) -> int:
        return int(self.kind.numel())

    def centers_at(self, frame: int) -> torch.Tensor:
        """Primitive centres ``[N, 3]`` at frame ``frame`` (−1, 0 or 1)."""
        return self.center + self.velocity * (frame * self.frame_dt)

    def world_from_ego(self, frame: int) -> torch.Tensor:
        """``[4, 4]`` ego (at ``frame``) → world."""
        yaw = float(self.ego_yaw[frame + 1])
        out = torch.eye(4)
        out[0, 0], out[0, 1], out[1, 0], out[1, 1] = math.cos(yaw), -math.sin(yaw), math.sin(yaw), math.cos(yaw)
        out[:3, 3] = self.ego_xyz[frame + 1]
        return out

    def ground_at(self, y: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Ground kind and height at world ``y`` ``[...]`` → ``(kind int64 [...], height [...])``."""
        idx = torch.searchsorted(self.strip_edges, y.contiguous(), right=True) - 1
        inside = (idx >= 0) & (idx < self.strip_kind.numel())
        idx = idx.clamp(0, self.strip_kind.numel() - 1)
        kind = torch.where(inside, self.strip_kind[idx], torch.full_like(idx, int(Kind.TERRAIN)))
        height = torch.where(inside, self.strip_height[idx], torch.zeros_like(y))
        return kind, height


class _Builder:
    """Accumulates primitives in numpy before one conversion to tensors."""

    def __init__(self, rng: np.random.Generator) -> None:
        self.rng = rng
        self.rows: list[tuple] = []

    def add(self, kind: Kind, center, half, yaw: float = 0.0, color=(0.5, 0.5, 0.5), shape: int = BOX,
            velocity=(0.0, 0.0, 0.0), params=None, ground: bool = False) -> None:
        if params is None:
            params = (self.rng.uniform(0, 100), 0.0, 0.0)
        self.rows.append((shape, int(kind), tuple(center), tuple(half), yaw, tuple(velocity), tuple(color),
                          tuple(params), ground))

    def jitter(self, color, amount: float = 0.06) -> np.ndarray:
        return np.clip(np.asarray(color) * (1 + self.rng.uniform(-amount, amount, 3)), 0, 1)


def _rotate(yaw: float, x: float, y: float) -> tuple[float, float]:
    return math.cos(yaw) * x - math.sin(yaw) * y, math.sin(yaw) * x + math.cos(yaw) * y


def _strip(side: float, lo: float, hi: float, kind: Kind, height: float) -> tuple[float, float, int, float]:
    """A ground strip at distances ``lo..hi`` from the road centre on ``side`` (+1 left, −1 right)."""
    return (lo, hi, int(kind), height) if side > 0 else (-hi, -lo, int(kind), height)


def _vehicle(b: _Builder, kind: Kind, x: float, y: float, yaw: float, speed: float) -> None:
    """A car, truck or bus of boxes (body, cabin or cargo, two wheel axles) with its length along ``yaw``."""
    rng = b.rng
    vel = (speed * math.cos(yaw), speed * math.sin(yaw), 0.0)
    paint = b.jitter(_PAINTS[rng.integers(len(_PAINTS))])
    glass = (0.08, 0.10, 0.13)
    tyre = (0.04, 0.04, 0.04)

    def part(dx, half, z, color, texture=0.0):
        ox, oy = _rotate(yaw, dx, 0.0)
        b.add(kind, (x + ox, y + oy, z), half, yaw, color, velocity=vel,
              params=(rng.uniform(0, 100), texture, 0.0))

    if kind == Kind.CAR:
        length, width, height = rng.uniform(3.9, 4.9), rng.uniform(1.7, 1.95), rng.uniform(1.4, 1.65)
        part(0.0, (length / 2, width / 2, 0.33), 0.63, paint)
        part(-0.08 * length, (0.26 * length, width / 2 - 0.08, (height - 0.96) / 2), (height + 0.96) / 2,
             glass, 1.0)
        axle = length / 2 - 0.75
    elif kind == Kind.TRUCK:
        length, width = rng.uniform(6.5, 9.0), rng.uniform(2.3, 2.5)
        cab, cargo_h = 2.1, rng.uniform(3.0, 3.6)
        part(length / 2 - cab / 2, (cab / 2, width / 2, 1.2), 1.6, paint)
        part(-(cab + 0.1) / 2, ((length - cab - 0.1) / 2, width / 2 + 0.03, (cargo_h - 0.6) / 2),
             (cargo_h + 0.6) / 2, b.jitter((0.85, 0.85, 0.82)))
        axle = length / 2 - 1.2
    else:
        length, width, height = rng.uniform(10.0, 12.0), 2.5, rng.uniform(3.0, 3.3)
        part(0.0, (length / 2, width / 2, (height - 0.4) / 2), (height + 0.4) / 2, paint, 2.0)
        axle = length / 2 - 2.2
    for dx in (axle, -axle):
        part(dx, (0.33, width / 2 - 0.03, 0.17), 0.17, tyre)


def _person(b: _Builder, kind: Kind, x: float, y: float, speed: float) -> None:
    rng = b.rng
    s = rng.uniform(0.9, 1.1)
    yaw = 0.0 if speed >= 0 else math.pi
    vel = (speed, 0.0, 0.0)
    b.add(kind, (x, y, 0.42 * s), (0.12, 0.17, 0.42 * s), yaw, b.jitter((0.12, 0.14, 0.25)), velocity=vel)
    b.add(kind, (x, y, 1.14 * s), (0.14, 0.21, 0.30 * s), yaw, b.jitter(_CLOTHES[rng.integers(len(_CLOTHES))]),
          velocity=vel)
    b.add(kind, (x, y, 1.58 * s), (0.10, 0.11, 0.13 * s), yaw, b.jitter((0.78, 0.60, 0.48)), ELLIPSOID,
          velocity=vel)


def _tree(b: _Builder, x: float, y: float) -> None:
    rng = b.rng
    trunk_h = rng.uniform(1.8, 3.2)
    b.add(Kind.TRUNK, (x, y, trunk_h / 2), (0.16, 0.16, trunk_h / 2), rng.uniform(0, math.pi),
          b.jitter((0.33, 0.22, 0.13)))
    r, rz = rng.uniform(1.4, 2.8), rng.uniform(1.3, 2.4)
    b.add(Kind.VEGETATION, (x, y, trunk_h + 0.7 * rz), (r, r * rng.uniform(0.85, 1.1), rz), rng.uniform(0, math.pi),
          b.jitter((0.20, 0.42, 0.14), 0.2), ELLIPSOID)


def _building(b: _Builder, center, half, yaw: float) -> None:
    """A building box: a jittered facade colour and window texture (noise offset, floor height, bay width)."""
    rng = b.rng
    b.add(Kind.BUILDING, center, half, yaw, b.jitter(_FACADES[rng.integers(len(_FACADES))], 0.08),
          params=(rng.uniform(0, 100), rng.uniform(2.6, 3.6), rng.uniform(3.0, 3.6)))


@dataclass
class _Road:
    """The road of a scene: ``lanes`` lanes of width ``lane_w`` each way, along x in ``x_lo..x_hi``."""

    x_lo: float
    x_hi: float
    lanes: int
    lane_w: float

    @property
    def x_mid(self) -> float:
        return (self.x_lo + self.x_hi) / 2

    @property
    def x_len(self) -> float:
        return self.x_hi - self.x_lo

    @property
    def half_width(self) -> float:
        return self.lanes * self.lane_w

    def lane_lines(self) -> list[tuple[float, float]]:
        """``(y, dashed)`` of the centre line (dashed on a one-lane-each-way road), lane and edge lines."""
        road = self.half_width
        lines = [(0.0, 1.0 if self.lanes == 1 else 0.0)]
        for i in range(1, self.lanes):
            lines += [(i * self.lane_w, 1.0), (-i * self.lane_w, 1.0)]
        return lines + [(road - 0.25, 0.0), (-(road - 0.25), 0.0)]


@dataclass
class _Side:
    """One side of the road (``side`` +1 left, −1 right): its ground strips from the kerb outwards and what
    stands on them. ``front`` is where the buildings (or the hedge) begin."""

    side: float
    parking: bool
    walk_lo: float
    walk_hi: float
    terrain_w: float
    front: float
    built: bool
    strips: list[tuple[float, float, int, float]]


def _draw_road(rng: np.random.Generator, rig: str) -> _Road:
    x_lo, x_hi = (-40.0, 95.0) if rig == "mono" else (-85.0, 85.0)
    lanes = int(rng.integers(1, 3))
    return _Road(x_lo, x_hi, lanes, rng.uniform(3.0, 3.6))


def _draw_ego(rng: np.random.Generator, road: _Road, frame_dt: float,
              ego_height: float) -> tuple[float, list[tuple[float, float, float]], list[float]]:
    """The ego in the rightmost lane, heading along +x with a small yaw and yaw rate → (speed, xyz, yaw)
    at frames −1, 0, 1."""
    ego_speed = rng.uniform(4.0, 11.0)
    ego_y = -(road.lanes - 0.5) * road.lane_w + rng.uniform(-0.3, 0.3)
    yaw0, yaw_rate = rng.uniform(-0.03, 0.03), rng.uniform(-0.06, 0.06)
    ego_xyz, ego_yaw = [], []
    for f in (-1, 0, 1):
        mid = yaw0 + yaw_rate * f * frame_dt / 2
        step = ego_speed * f * frame_dt
        ego_xyz.append((step * math.cos(mid), ego_y + step * math.sin(mid), ego_height))
        ego_yaw.append(yaw0 + yaw_rate * f * frame_dt)
    return ego_speed, ego_xyz, ego_yaw


def _median_barrier(b: _Builder, road: _Road) -> bool:
    """A barrier along the centre line of some two-lane roads; whether one was placed."""
    if road.lanes == 2 and b.rng.uniform() < 0.3:
        b.add(Kind.BARRIER, (road.x_mid, 0.0, 0.42), (road.x_len / 2, 0.28, 0.42), 0.0,
              b.jitter((0.72, 0.72, 0.70)), params=(b.rng.uniform(0, 100), 0.0, 0.0))
        return True
    return False


def _draw_side(b: _Builder, road: _Road, side: float) -> _Side:
    """The strips of one side: an optional parking strip, the raised sidewalk (a ground primitive), an
    optional terrain strip; then where the buildings start and whether the side is built up."""
    rng = b.rng
    edge = road.half_width
    strips = []
    parking = rng.uniform() < 0.5
    if parking:
        width = rng.uniform(2.2, 2.6)
        strips.append(_strip(side, edge, edge + width, Kind.PARKING, 0.0))
        edge += width
    walk_w, curb = rng.uniform(1.8, 4.0), rng.uniform(0.12, 0.18)
    strips.append(_strip(side, edge, edge + walk_w, Kind.SIDEWALK, curb))
    b.add(Kind.SIDEWALK, (road.x_mid, side * (edge + walk_w / 2), curb / 2), (road.x_len / 2, walk_w / 2, curb / 2),
          color=b.jitter((0.62, 0.61, 0.58)), ground=True)
    walk_lo, walk_hi = edge, edge + walk_w
    terrain_w = 0.0 if rng.uniform() < 0.5 else rng.uniform(2.0, 8.0)
    front = walk_hi + terrain_w + rng.uniform(0.0, 2.0)
    built = rng.uniform() < 0.85
    return _Side(side, parking, walk_lo, walk_hi, terrain_w, front, built, strips)


def _buildings(b: _Builder, road: _Road, s: _Side) -> None:
    """A row of buildings along the side, some set back or slightly turned, with gaps between them."""
    rng = b.rng
    x = road.x_lo - rng.uniform(0, 10)
    while x < road.x_hi:
        width = rng.uniform(8.0, 25.0)
        depth = rng.uniform(8.0, 18.0)
        height = rng.uniform(4.0, 18.0) if rng.uniform() < 0.9 else rng.uniform(18.0, 30.0)
        setback = 0.0 if rng.uniform() < 0.6 else rng.uniform(0.0, 3.0)
        yaw = 0.0 if rng.uniform() < 0.8 else rng.uniform(-0.08, 0.08)
        y_c = s.side * (s.front + setback + depth / 2 + abs(yaw) * width / 2)
        _building(b, (x + width / 2, y_c, height / 2), (width / 2, depth / 2, height / 2), yaw)
        gap = rng.choice([0.0, rng.uniform(1.0, 5.0), rng.uniform(8.0, 15.0)], p=[0.5, 0.35, 0.15])
        x += width + gap


def _green_side(b: _Builder, road: _Road, s: _Side) -> None:
    """An unbuilt side: a hedge behind a fence, and trees scattered behind them."""
    rng = b.rng
    hedge_h = rng.uniform(0.8, 2.0)
    b.add(Kind.VEGETATION, (road.x_mid, s.side * (s.front + 0.6), hedge_h / 2), (road.x_len / 2, 0.6, hedge_h / 2),
          color=b.jitter((0.18, 0.38, 0.12), 0.15))
    b.add(Kind.FENCE, (road.x_mid, s.side * (s.front - 0.3), 0.65), (road.x_len / 2, 0.04, 0.65),
          color=b.jitter((0.45, 0.35, 0.25)), params=(rng.uniform(0, 100), rng.uniform(0.15, 0.3), 0.0))
    for _ in range(int(rng.integers(4, 10))):
        _tree(b, rng.uniform(road.x_lo, road.x_hi), s.side * (s.front + rng.uniform(3.0, 15.0)))


def _terrain_fence(b: _Builder, road: _Road, s: _Side) -> None:
    """Sometimes a fence between the sidewalk and the terrain strip (no draw when there is no terrain)."""
    rng = b.rng
    if s.terrain_w > 0 and rng.uniform() < 0.4:
        b.add(Kind.FENCE, (road.x_mid, s.side * (s.walk_hi + 0.15), 0.6), (road.x_len / 2, 0.04, 0.6),
              color=b.jitter((0.55, 0.55, 0.55)), params=(rng.uniform(0, 100), rng.uniform(0.1, 0.25), 0.0))


def _street_trees(b: _Builder, road: _Road, s: _Side) -> None:
    """Trees every 7–14 m in the terrain strip, or on the sidewalk where there is none."""
    rng = b.rng
    x = road.x_lo + rng.uniform(0, 10)
    tree_y = s.walk_hi + s.terrain_w / 2 if s.terrain_w > 0 else s.walk_hi - 0.8
    tree_p = rng.uniform(0.3, 0.9)
    while x < road.x_hi:
        if rng.uniform() < tree_p:
            _tree(b, x, s.side * tree_y)
        x += rng.uniform(7.0, 14.0)


def _lamp_posts(b: _Builder, road: _Road, s: _Side) -> None:
    """Lamp posts (a mast and an arm over the road) every 18–30 m at the kerb."""
    rng = b.rng
    x = road.x_lo + rng.uniform(0, 20)
    while x < road.x_hi:
        height = rng.uniform(5.0, 8.0)
        y_p = s.side * (s.walk_lo + 0.4)
        b.add(Kind.POLE, (x, y_p, height / 2), (0.09, 0.09, height / 2), 0.0, b.jitter((0.45, 0.46, 0.48)))
        b.add(Kind.POLE, (x, y_p - s.side * 0.7, height - 0.05), (0.05, 0.7, 0.04), 0.0,
              b.jitter((0.45, 0.46, 0.48)))
        x += rng.uniform(18.0, 30.0)


def _signs(b: _Builder, road: _Road, s: _Side) -> None:
    """Up to two sign posts at the kerb, each a pole and a red, blue or yellow plate."""
    rng = b.rng
    for _ in range(int(rng.integers(0, 3))):
        x = rng.uniform(road.x_lo, road.x_hi)
        y_p = s.side * (s.walk_lo + 0.3)
        b.add(Kind.POLE, (x, y_p, 1.3), (0.05, 0.05, 1.3), 0.0, b.jitter((0.5, 0.5, 0.52)))
        sign = [(0.75, 0.1, 0.1), (0.1, 0.25, 0.7), (0.85, 0.85, 0.2)][int(rng.integers(3))]
        b.add(Kind.TRAFFIC_SIGN, (x - 0.05, y_p, 2.85), (0.03, 0.35, 0.35), 0.0, b.jitter(sign))


def _parked_vehicles(b: _Builder, road: _Road, s: _Side) -> None:
    """Cars (and a few trucks) parked either way round on the parking strip."""
    rng = b.rng
    slot_y = s.side * (road.half_width + 1.2)
    x = road.x_lo + rng.uniform(0, 6)
    occupancy = rng.uniform(0.3, 0.85)
    while x < road.x_hi:
        if rng.uniform() < occupancy:
            kind = Kind.CAR if rng.uniform() < 0.95 else Kind.TRUCK
            yaw = (0.0 if rng.uniform() < 0.5 else math.pi) + rng.uniform(-0.05, 0.05)
            _vehicle(b, kind, x, slot_y + rng.uniform(-0.2, 0.2), yaw, 0.0)
            x += 10.0 if kind == Kind.TRUCK else 0.0
        x += rng.uniform(5.5, 7.5)


def _lane_traffic(b: _Builder, road: _Road, side: float, ego_speed: float, dynamic: bool) -> None:
    """Cars, trucks and buses in the lanes of one side, driving on the right; the ego's own lane keeps
    14 m clear around the ego and follows the ego's speed."""
    rng = b.rng
    for lane in range(road.lanes):
        lane_y = side * (lane + 0.5) * road.lane_w
        heading = 0.0 if side < 0 else math.pi
        own = side < 0 and lane == road.lanes - 1
        x = road.x_lo + rng.uniform(0, 20)
        while x < road.x_hi:
            if not own or abs(x) > 14.0:
                u = rng.uniform()
                kind = Kind.CAR if u < 0.85 else (Kind.TRUCK if u < 0.95 else Kind.BUS)
                if not dynamic:
                    speed = 0.0
                elif own:
                    speed = ego_speed + rng.uniform(-1.0, 1.0)
                else:
                    speed = rng.uniform(0.0, 12.0) if rng.uniform() < 0.8 else 0.0
                _vehicle(b, kind, x, lane_y + rng.uniform(-0.3, 0.3), heading + rng.uniform(-0.03, 0.03), speed)
                x += 14.0 if kind != Kind.CAR else 6.0
            x += rng.uniform(8.0, 35.0)


def _pedestrians(b: _Builder, road: _Road, s: _Side, dynamic: bool) -> None:
    """A Poisson(3) number of pedestrians on the sidewalk, half of them walking along it."""
    rng = b.rng
    for _ in range(int(rng.poisson(3.0))):
        speed = 0.0 if not dynamic or rng.uniform() < 0.5 else rng.choice([-1.0, 1.0]) * rng.uniform(0.8, 1.6)
        _person(b, Kind.PERSON, rng.uniform(road.x_lo + 5, road.x_hi - 5),
                s.side * rng.uniform(s.walk_lo + 0.6, s.walk_hi - 0.4), speed)


def _bicycles(b: _Builder, road: _Road, s: _Side) -> None:
    """Up to two bicycles parked at the back of the sidewalk."""
    rng = b.rng
    for _ in range(int(rng.integers(0, 3))):
        b.add(Kind.BICYCLE, (rng.uniform(road.x_lo, road.x_hi), s.side * (s.walk_hi - 0.5), 0.5), (0.85, 0.05, 0.5),
              0.0, b.jitter(_PAINTS[rng.integers(len(_PAINTS))]))


def _cones(b: _Builder, road: _Road, side: float) -> None:
    """Sometimes a row of three to six traffic cones at the road edge."""
    rng = b.rng
    if rng.uniform() < 0.4:
        x = rng.uniform(road.x_lo + 10, road.x_hi - 10)
        for i in range(int(rng.integers(3, 7))):
            b.add(Kind.TRAFFIC_CONE, (x + 2.0 * i, side * (road.half_width - 0.4), 0.36), (0.16, 0.16, 0.36), 0.0,
                  b.jitter((0.95, 0.42, 0.05)))


def _cross_streets(b: _Builder, road: _Road) -> None:
    """Rows of buildings across both ends of the road that close the view."""
    rng = b.rng
    for x_end, sign in ((road.x_hi, 1.0), (road.x_lo, -1.0)):
        y = -70.0
        while y < 70.0:
            width = rng.uniform(10.0, 25.0)
            height = rng.uniform(6.0, 25.0)
            depth = rng.uniform(10.0, 16.0)
            _building(b, (x_end + sign * (8.0 + depth / 2), y + width / 2, height / 2),
                      (depth / 2, width / 2, height / 2), 0.0)
            y += width + rng.uniform(0.0, 3.0)


def generate_scene(rig: str, rng: np.random.Generator, frame_dt: float, ego_height: float,
                   dynamic: bool = True) -> Scene:
    """Draw one street scene.

    The recipe below lists the scene's elements in the order they draw from ``rng``; that order is part of
    the generator's output (``tests/test_golden.py``), so a new element goes after the existing ones and a
    change to it bumps ``GENERATOR_VERSION``.

    Args:
        rig: ``mono`` (content mostly ahead of the ego) or ``surround`` (content all around).
        rng: the only source of randomness.
        frame_dt: seconds between the frames of the clip.
        ego_height: height of the ego origin above the ground.
        dynamic: whether vehicles and pedestrians may move between frames.
    """
    if rig not in KIND_TO_CLASS:
        raise ValueError(f"rig must be one of {sorted(KIND_TO_CLASS)}, got {rig!r}")
    b = _Builder(rng)
    road = _draw_road(rng, rig)
    strips = [(-road.half_width, road.half_width, int(Kind.ROAD), 0.0)]
    lane_lines = road.lane_lines()
    asphalt = b.jitter((0.30, 0.30, 0.31), 0.1)
    ego_speed, ego_xyz, ego_yaw = _draw_ego(rng, road, frame_dt, ego_height)
    if _median_barrier(b, road):
        lane_lines = [line for line in lane_lines if line[0] != 0.0]
    for side in (1.0, -1.0):
        s = _draw_side(b, road, side)
        strips += s.strips
        if s.built:
            _buildings(b, road, s)
        else:
            _green_side(b, road, s)
        _terrain_fence(b, road, s)
        _street_trees(b, road, s)
        _lamp_posts(b, road, s)
        _signs(b, road, s)
        if s.parking:
            _parked_vehicles(b, road, s)
        _lane_traffic(b, road, side, ego_speed, dynamic)
        _pedestrians(b, road, s, dynamic)
        _bicycles(b, road, s)
        if rig == "surround":  # KITTI has no cone class (see KIND_TO_CLASS)
            _cones(b, road, side)
    _cross_streets(b, road)
    return _assemble(b.rows, strips, lane_lines, ego_xyz, ego_yaw, asphalt, frame_dt)


def _assemble(rows: list[tuple], strips: list[tuple[float, float, int, float]], lane_lines: list,
              ego_xyz: list, ego_yaw: list, asphalt: np.ndarray, frame_dt: float) -> Scene:
    """The builder's rows and the ground strips (sorted by y) as a ``Scene`` of tensors."""
    table = sorted(strips)
    edges = [table[0][0]] + [row[1] for row in table]
    return Scene(
        shape=torch.tensor([r[0] for r in rows], dtype=torch.int64),
        kind=torch.tensor([r[1] for r in rows], dtype=torch.int64),
        center=torch.tensor([r[2] for r in rows], dtype=torch.float32),
        half=torch.tensor([r[3] for r in rows], dtype=torch.float32),
        yaw=torch.tensor([r[4] for r in rows], dtype=torch.float32),
        velocity=torch.tensor([r[5] for r in rows], dtype=torch.float32),
        color=torch.tensor(np.array([r[6] for r in rows]), dtype=torch.float32),
        params=torch.tensor([r[7] for r in rows], dtype=torch.float32),
        ground=torch.tensor([r[8] for r in rows], dtype=torch.bool),
        strip_edges=torch.tensor(edges, dtype=torch.float32),
        strip_kind=torch.tensor([row[2] for row in table], dtype=torch.int64),
        strip_height=torch.tensor([row[3] for row in table], dtype=torch.float32),
        lane_lines=torch.tensor(lane_lines, dtype=torch.float32),
        ego_xyz=torch.tensor(ego_xyz, dtype=torch.float32),
        ego_yaw=torch.tensor(ego_yaw, dtype=torch.float32),
        road_color=torch.tensor(asphalt, dtype=torch.float32),
        frame_dt=frame_dt,
    )
