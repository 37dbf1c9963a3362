"""A Scene turned into ego-frame geometry that cameras and the LiDAR share.

`build_mesh(scene)` runs once per frame; the three cameras and the LiDAR then read the
same arrays. It produces
- ground layers: flat polygons at z = 0 (road, sidewalks, crosswalks, lane markings),
  in the order they are painted;
- quads: every 3D face a camera may see (box faces of actors, poles, lamp housings;
  building walls, roofs and window bands; decals such as lamps, headlights, sign faces),
  each with an outward normal and a shaded base colour, sorted in draw order;
- boxes and building footprints for the LiDAR's ray casting.
The town's static geometry is prepared once per map in `static_mesh.py`; colours and
reflectivities are in `materials.py`.

Frames: everything here is in the ego frame of `world/geometry.py` (x forward, y left,
z up, origin on the ground under the ego's centre), metres.

Draw order (painter's algorithm, far to near). The three cameras share one optical
centre, so the order is computed once per frame:
- faces of one convex box never overlap once back faces are culled, so within a box
  any order works; boxes of one actor go far to near by their centre's distance;
- items (actors, lights, signs) go far to near by distance;
- buildings are big, so distance alone gets them wrong (a car parked along a long wall
  is nearer than the wall's centre, yet in front of it). Instead an item is drawn just
  before the farthest building it is *behind*: behind all of that building's camera-facing
  walls (for a convex footprint a point the building can hide lies behind every wall
  the camera sees, and a point in front of any of them can't be hidden by it).
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

import numpy as np

from interfuser_lite.sensors.materials import (
    GLASS_RGB,
    HEADLIGHT_RGB,
    HOUSING_RGB,
    LAMP_DARK_RGB,
    LAMP_LIT_RGB,
    LEGS_RGB,
    POLE_RGB,
    REFLECT_POLE,
    REFLECT_SOFT,
    REFLECT_VEHICLE,
    SIGN_BACK_RGB,
    SIGN_BAR_RGB,
    SIGN_RED_RGB,
    SKIN_RGBS,
    TAILLIGHT_RGB,
    shade,
)
from interfuser_lite.sensors.static_mesh import StaticCache, static_cache
from interfuser_lite.world.geometry import world_to_ego
from interfuser_lite.world.scene import BICYCLE, GREEN, PEDESTRIAN, RED, TRUCK, YELLOW, Scene
from interfuser_lite.world.weather import Weather

MAX_RANGE_M = 80.0            # [m] geometry farther than this from the ego is not drawn
# Thin ground paint is sub-pixel beyond ~50 m (a 0.15 m line is 0.5 px there): skip it.
LAYER_RANGE_M = {"crosswalk": 50.0, "marking": 50.0}
EYE_X_M, EYE_Z_M = 1.3, 2.3   # [m] the cameras' shared optical centre, ego frame

# Traffic light geometry (oversized against real ones, so a light 40 m away still covers
# a few pixels of the 400x300 camera: the focus view's job is to make it readable).
POLE_SIDE_M = 0.15            # [m] square pole section
HOUSING_W_M = 0.70            # [m] across the approach
HOUSING_D_M = 0.35            # [m] along it
HOUSING_H_M = 1.80            # [m] tall, sitting on top of the pole
LAMP_SIDE_M = 0.50            # [m] lamp diameter (drawn as an octagon)
LAMP_GAP_M = 0.08             # [m] between lamps
SIGN_DIAMETER_M = 0.80        # [m] stop sign octagon
SIGN_POLE_SIDE_M = 0.08       # [m]

# Box face table: corner indices (local corners ordered as in _box_corners) and local normals.
_BOX_FACES = np.array([
    [0, 3, 7, 4],  # front  (+x)
    [1, 5, 6, 2],  # rear   (-x)
    [0, 4, 5, 1],  # left   (+y)
    [3, 2, 6, 7],  # right  (-y)
    [4, 7, 6, 5],  # top    (+z)
    [0, 1, 2, 3],  # bottom (-z)
])
_BOX_NORMALS = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], float)


@dataclass
class Box:
    """An oriented box part, world frame: centre (x, y) on its footprint, yaw, full extents, z span."""

    item: int
    x: float
    y: float
    yaw: float
    length: float
    width: float
    z0: float
    z1: float
    rgb: tuple[int, int, int]
    reflect: float = REFLECT_VEHICLE
    lidar: bool = True      # the LiDAR sees it (actor parts are cast as one whole-actor box instead)


@dataclass
class SceneMesh:
    """Per-frame geometry, ego frame. Q quads, already sorted in draw order (far to near); B LiDAR boxes."""

    ground: list[tuple[str, np.ndarray, np.ndarray, tuple[int, int, int]]]
    # ^ (layer name, vertices (M, 2) [m], polygon starts (P + 1,), RGB) in paint order
    quads: np.ndarray        # (Q, 4, 3) [m] face corners
    normals: np.ndarray      # (Q, 3) outward unit normals
    rgb: np.ndarray          # (Q, 3) float base colour, shading applied
    emissive: np.ndarray     # (Q,) bool: lamps and headlights ignore light and shading
    boxes: np.ndarray        # (B, 7) [x, y, yaw, half_length, half_width, z0, z1] ego frame
    box_reflect: np.ndarray  # (B,)
    buildings: list[tuple[np.ndarray, float]]  # (footprint (K, 2) ego, CCW; height [m])
    ego_yaw_world: float
    memo: dict = field(default_factory=dict)   # per-frame results shared by the cameras


def _box_corners(b: np.ndarray) -> np.ndarray:
    """(B, 8) boxes [x, y, yaw, L, W, z0, z1] -> (B, 8, 3) corners (bottom 4 then top 4)."""
    hl, hw = 0.5 * b[:, 3:4], 0.5 * b[:, 4:5]
    lx = np.concatenate([hl, -hl, -hl, hl], 1)          # front-left, rear-left, rear-right, front-right
    ly = np.concatenate([hw, hw, -hw, -hw], 1)
    c, s = np.cos(b[:, 2:3]), np.sin(b[:, 2:3])
    x = b[:, 0:1] + c * lx - s * ly
    y = b[:, 1:2] + s * lx + c * ly
    bottom = np.stack([x, y, np.repeat(b[:, 5:6], 4, 1)], -1)
    top = np.stack([x, y, np.repeat(b[:, 6:7], 4, 1)], -1)
    return np.concatenate([bottom, top], 1)


def _octagon(centre: np.ndarray, right: np.ndarray, up: np.ndarray, diameter: float) -> np.ndarray:
    """A regular octagon in the plane (right, up) as 3 convex quads, (3, 4, 3)."""
    r = 0.5 * diameter / math.cos(math.pi / 8)   # circumradius for the given flat-to-flat size
    ang = math.pi / 8 + np.arange(8) * math.pi / 4
    v = centre + r * (np.cos(ang)[:, None] * right + np.sin(ang)[:, None] * up)  # CCW from the right
    # vertices 0..7: split into a top trapezoid (0,1,2,3), a middle quad (0,3,4,7), bottom (4,5,6,7).
    return np.stack([v[[0, 1, 2, 3]], v[[7, 0, 3, 4]], v[[7, 4, 5, 6]]])


def _rect(centre: np.ndarray, right: np.ndarray, up: np.ndarray, w: float, h: float) -> np.ndarray:
    """(1, 4, 3) rectangle in the plane (right, up)."""
    r, u = 0.5 * w * right, 0.5 * h * up
    return np.stack([centre + r - u, centre + r + u, centre - r + u, centre - r - u])[None]


@functools.lru_cache(maxsize=4096)
def _lamp_quads(x: float, y: float, yaw: float, pole_height: float) -> tuple[np.ndarray, ...]:
    """The red, yellow and green lamp octagons (3 quads each) on a light housing's face (lights don't move)."""
    face, right = np.array([math.cos(yaw), math.sin(yaw), 0.0]), np.array([math.sin(yaw), -math.cos(yaw), 0.0])
    pitch = LAMP_SIDE_M + LAMP_GAP_M
    top = pole_height + 0.5 * HOUSING_H_M + pitch   # red lamp centre; yellow and green below
    return tuple(_octagon(np.array([x, y, top - k * pitch]) + face * (0.5 * HOUSING_D_M + 0.02), right,
                          np.array([0.0, 0.0, 1.0]), LAMP_SIDE_M) for k in range(3))


@functools.lru_cache(maxsize=4096)
def _sign_quads(x: float, y: float, yaw: float, pole_height: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A stop sign's red front octagon, its white bar and its grey back octagon."""
    face, right = np.array([math.cos(yaw), math.sin(yaw), 0.0]), np.array([math.sin(yaw), -math.cos(yaw), 0.0])
    up = np.array([0.0, 0.0, 1.0])
    centre = np.array([x, y, pole_height + 0.5 * SIGN_DIAMETER_M])
    front = centre + face * (0.5 * SIGN_POLE_SIDE_M + 0.01)
    back = centre + face * (0.5 * SIGN_POLE_SIDE_M - 0.005)
    return (_octagon(front, right, up, SIGN_DIAMETER_M),
            _rect(front + 0.005 * face, right, up, 0.55 * SIGN_DIAMETER_M, 0.16 * SIGN_DIAMETER_M),
            _octagon(back, -right, up, SIGN_DIAMETER_M))


def _actor_parts(item: int, a, night: bool) -> tuple[list[Box], list[tuple[np.ndarray, np.ndarray, tuple, bool, int]]]:
    """Box parts and decals (quads, normal, rgb, emissive, parent part) of one actor, world frame."""
    L, W, H, rgb = a.length, a.width, a.height, tuple(int(c) for c in a.color)
    c, s = math.cos(a.yaw_rad), math.sin(a.yaw_rad)
    fwd, left = np.array([c, s, 0.0]), np.array([-s, c, 0.0])
    up = np.array([0.0, 0.0, 1.0])

    def at(dx: float, dy: float = 0.0) -> tuple[float, float]:
        return a.x + c * dx - s * dy, a.y + s * dx + c * dy

    parts: list[Box] = []
    decals = []
    if a.kind == PEDESTRIAN:
        skin = SKIN_RGBS[a.actor_id % len(SKIN_RGBS)]
        parts.append(Box(item, a.x, a.y, a.yaw_rad, 0.6 * L, 0.7 * W, 0.0, 0.47 * H, LEGS_RGB, REFLECT_SOFT, False))
        parts.append(Box(item, a.x, a.y, a.yaw_rad, 0.8 * L, W, 0.47 * H, 0.86 * H, rgb, REFLECT_SOFT, False))
        parts.append(Box(item, a.x, a.y, a.yaw_rad, 0.45 * L, 0.45 * W, 0.86 * H, H, skin, REFLECT_SOFT, False))
    elif a.kind == BICYCLE:
        skin = SKIN_RGBS[a.actor_id % len(SKIN_RGBS)]
        # Two wheels (thin dark slabs) and the top tube, then the rider.
        wheel = min(0.38 * L, 0.4 * H)
        for dx in (0.5 * L - 0.5 * wheel, -0.5 * L + 0.5 * wheel):
            wx, wy = at(dx)
            parts.append(Box(item, wx, wy, a.yaw_rad, wheel, 0.12 * W, 0.0, wheel, (30, 30, 34), REFLECT_SOFT, False))
        parts.append(Box(item, a.x, a.y, a.yaw_rad, 0.6 * L, 0.12 * W, 0.75 * wheel, 0.55 * H, rgb,
                         REFLECT_SOFT, False))
        rx, ry = at(-0.1 * L)
        parts.append(Box(item, rx, ry, a.yaw_rad, 0.3 * L, 0.7 * W, 0.55 * H, 0.86 * H, rgb, REFLECT_SOFT, False))
        parts.append(Box(item, rx, ry, a.yaw_rad, 0.14 * L, 0.4 * W, 0.86 * H, H, skin, REFLECT_SOFT, False))
    elif a.kind == TRUCK:
        cx, cy = at(0.5 * L - 0.14 * L)
        parts.append(Box(item, cx, cy, a.yaw_rad, 0.28 * L, W, 0.0, 0.78 * H, rgb, REFLECT_VEHICLE, False))
        bx, by = at(-0.5 * L + 0.35 * L)
        cargo = tuple(int(0.5 * v + 0.5 * 225) for v in rgb)  # lighter cargo box
        parts.append(Box(item, bx, by, a.yaw_rad, 0.70 * L, W, 0.0, H, cargo, REFLECT_VEHICLE, False))
        front = np.array([*at(0.5 * L + 0.02), 0.55 * H])
        decals.append((_rect(front, -left, up, 0.85 * W, 0.3 * H), fwd, GLASS_RGB, False, 0))
    else:  # car (and any unknown kind): a body and a glass cabin
        parts.append(Box(item, a.x, a.y, a.yaw_rad, L, W, 0.0, 0.5 * H, rgb, REFLECT_VEHICLE, False))
        cx, cy = at(-0.08 * L)
        cabin = tuple(int(0.7 * g + 0.3 * v) for g, v in zip(GLASS_RGB, rgb))
        parts.append(Box(item, cx, cy, a.yaw_rad, 0.55 * L, 0.9 * W, 0.5 * H, H, cabin, REFLECT_VEHICLE, False))
    if night and a.kind != PEDESTRIAN:
        rear_part = 0 if a.kind not in (TRUCK, BICYCLE) else 1   # the body / cargo box / rear wheel
        lamp_w = 0.12 * W if a.kind == BICYCLE else 0.22 * W
        ys = (0.0,) if a.kind == BICYCLE else (0.33 * W, -0.33 * W)
        for dy in ys:
            front = np.array([*at(0.5 * L + 0.02, dy), 0.32 * H])
            decals.append((_rect(front, -left, up, lamp_w, 0.1 * H), fwd, HEADLIGHT_RGB, True, 0))
            rear = np.array([*at(-0.5 * L - 0.02, dy), 0.35 * H])
            decals.append((_rect(rear, left, up, lamp_w, 0.08 * H), -fwd, TAILLIGHT_RGB, True, rear_part))
    return parts, decals


@dataclass
class _Items:
    """Actors, traffic lights and stop signs near the ego, as world-frame parts (the second stage of
    `build_mesh`): item k is the k-th object kept; its boxes and decals carry k."""

    parts: list[Box] = field(default_factory=list)
    decals: list[tuple] = field(default_factory=list)   # (quads, normal, rgb, emissive, item)
    decal_parent: list[int] = field(default_factory=list)   # index into `parts` the decal is painted on
    lidar_boxes: list[tuple] = field(default_factory=list)  # (x, y, yaw, length, width, z0, z1, reflect) world
    item_xy: list[np.ndarray] = field(default_factory=list)

    def add_actor(self, item: int, a, night: bool) -> None:
        p, d = _actor_parts(item, a, night)
        first = len(self.parts)
        self.parts += p
        for quads, normal, rgb, emissive, parent in d:
            self.decals.append((quads, normal, rgb, emissive, item))
            self.decal_parent.append(first + parent)
        reflect = REFLECT_SOFT if a.kind in (PEDESTRIAN, BICYCLE) else REFLECT_VEHICLE
        self.lidar_boxes.append((a.x, a.y, a.yaw_rad, a.length, a.width, 0.0, a.height, reflect))

    def add_light(self, item: int, light, night: bool) -> None:
        yaw = light.facing_yaw_rad
        face = np.array([math.cos(yaw), math.sin(yaw), 0.0])
        ph = light.pole_height
        self.parts.append(Box(item, light.x, light.y, yaw, POLE_SIDE_M, POLE_SIDE_M, 0.0, ph, POLE_RGB, REFLECT_POLE))
        self.parts.append(Box(item, light.x, light.y, yaw, HOUSING_D_M, HOUSING_W_M, ph, ph + HOUSING_H_M,
                              HOUSING_RGB, REFLECT_POLE))
        housing = len(self.parts) - 1
        lamps = _lamp_quads(light.x, light.y, yaw, ph)
        for k, colour in enumerate((RED, YELLOW, GREEN)):
            lit = light.state == colour
            rgb = LAMP_LIT_RGB[colour] if lit else LAMP_DARK_RGB[colour]
            self.decals.append((lamps[k], face, rgb, lit, item))
            self.decal_parent.append(housing)

    def add_sign(self, item: int, sign, night: bool) -> None:
        yaw = sign.facing_yaw_rad
        face = np.array([math.cos(yaw), math.sin(yaw), 0.0])
        self.parts.append(Box(item, sign.x, sign.y, yaw, SIGN_POLE_SIDE_M, SIGN_POLE_SIDE_M, 0.0, sign.pole_height,
                              POLE_RGB, REFLECT_POLE))
        pole = len(self.parts) - 1
        front, bar, back = _sign_quads(sign.x, sign.y, yaw, sign.pole_height)
        self.decals.append((front, face, SIGN_RED_RGB, False, item))
        self.decals.append((bar, face, SIGN_BAR_RGB, False, item))
        self.decals.append((back, -face, SIGN_BACK_RGB, False, item))
        self.decal_parent += [pole, pole, pole]
        self.lidar_boxes.append((sign.x, sign.y, yaw, 0.03, SIGN_DIAMETER_M, sign.pole_height,
                                 sign.pole_height + SIGN_DIAMETER_M, REFLECT_POLE))


def build_mesh(scene: Scene, weather: Weather, max_range_m: float = MAX_RANGE_M) -> SceneMesh:
    """Everything the sensors can see of `scene`, in the ego frame (see the module docstring).

    Stages: ground layers; items (actors, lights, signs) as parts; their quads; the buildings'
    quads and draw slots; the painter's order; everything to the ego frame."""
    ego = scene.ego
    ego_xy = np.array([ego.x, ego.y])
    eye_world = ego_xy + np.array([math.cos(ego.yaw_rad) * EYE_X_M, math.sin(ego.yaw_rad) * EYE_X_M])

    def to_ego(p: np.ndarray) -> np.ndarray:
        return world_to_ego(p, ego_xy, ego.yaw_rad)

    cache = static_cache(scene.static)
    ground = _ground_layers(cache, ego_xy, max_range_m, to_ego)
    night = bool(weather.headlights)
    items = _Items()
    for objects, add in ((scene.actors, items.add_actor), (scene.lights, items.add_light),
                         (scene.stop_signs, items.add_sign)):
        for obj in objects:
            if abs(obj.x - ego.x) > max_range_m or abs(obj.y - ego.y) > max_range_m:
                continue
            add(len(items.item_xy), obj, night)
            items.item_xy.append(np.array([obj.x, obj.y]))
    quad_list, normal_list, rgb_list, emis_list, item_list, sub_list = _item_quads(items, eye_world)
    item_xy_arr = np.array(items.item_xy).reshape(-1, 2)
    item_dist = np.linalg.norm(item_xy_arr - eye_world, axis=1)
    slot, b_quads, b_normals, b_rgb, bidx, b_window, b_lit, buildings_ego = _building_quads(
        cache, ego_xy, eye_world, item_xy_arr, night, max_range_m, to_ego)

    quads = np.concatenate(quad_list + b_quads) if quad_list or b_quads else np.zeros((0, 4, 3))
    normals = np.concatenate(normal_list + b_normals) if normal_list or b_normals else np.zeros((0, 3))
    rgb = np.concatenate(rgb_list + b_rgb) if rgb_list or b_rgb else np.zeros((0, 3))
    # Lit windows at night keep their colour whatever the ambient light (like lamps).
    emissive = np.concatenate(emis_list + [b_lit & night]) if quads.size else np.zeros(0, bool)
    item_of = np.concatenate(item_list).astype(int) if item_list else np.zeros(0, int)
    subs = np.concatenate(sub_list) if sub_list else np.zeros(0)
    # Keys: (slot, kind: item 0 before building 1, -distance of the item, sub-order).
    k_slot = np.concatenate([slot[item_of], bidx])
    k_kind = np.concatenate([np.zeros(len(item_of)), np.ones(len(bidx))])
    k_dist = np.concatenate([-item_dist[item_of], np.zeros(len(bidx))])
    k_sub = np.concatenate([subs, b_window.astype(float)])     # windows after their building's walls
    order = np.lexsort((k_sub, k_dist, k_kind, k_slot))

    # ---- to the ego frame --------------------------------------------------------------------
    if len(quads):
        quads = np.concatenate([to_ego(quads[..., :2]), quads[..., 2:]], -1)
        normals = np.concatenate([to_ego(normals[:, :2] + ego_xy), normals[:, 2:]], -1)
    lb = np.array(items.lidar_boxes, float).reshape(-1, 8)
    boxes = np.zeros((len(lb), 7))
    if len(lb):
        boxes[:, :2] = to_ego(lb[:, :2])
        boxes[:, 2] = lb[:, 2] - ego.yaw_rad
        boxes[:, 3], boxes[:, 4] = 0.5 * lb[:, 3], 0.5 * lb[:, 4]
        boxes[:, 5], boxes[:, 6] = lb[:, 5], lb[:, 6]
    return SceneMesh(ground=ground, quads=quads[order], normals=normals[order], rgb=rgb[order],
                     emissive=emissive[order], boxes=boxes,
                     box_reflect=lb[:, 7].copy(), buildings=buildings_ego, ego_yaw_world=ego.yaw_rad)


def _ground_layers(cache: StaticCache, ego_xy: np.ndarray, max_range_m: float, to_ego) -> list[tuple]:
    """[(name, vertices (V, 2) ego [m], polygon starts (P + 1,), rgb)] of the ground layers in range."""
    ground = []
    for name, verts, starts, centre, radius, rgb, vert_poly in cache.layers:
        near = np.linalg.norm(centre - ego_xy, axis=1) - radius < min(max_range_m, LAYER_RANGE_M.get(name, max_range_m))
        if not near.any():
            continue
        idx = np.flatnonzero(near)
        lens = starts[idx + 1] - starts[idx]
        sel = near[vert_poly] if len(idx) < len(near) else slice(None)
        ground.append((name, to_ego(verts[sel]), np.concatenate([[0], np.cumsum(lens)]), rgb))
    return ground


def _item_quads(items: _Items, eye_world: np.ndarray) -> tuple[list, ...]:
    """World-frame quads of the items' parts (6 faces a box, vectorised) and decals: lists of
    (quads, normals, rgb, emissive, item, sub-order) arrays; appends the parts' LiDAR boxes."""
    quad_list, normal_list, rgb_list, emis_list, item_list, sub_list = [], [], [], [], [], []
    parts, decals = items.parts, items.decals
    if parts:
        arr = np.array([[p.x, p.y, p.yaw, p.length, p.width, p.z0, p.z1] for p in parts])
        corners = _box_corners(arr)                              # (P, 8, 3)
        q = corners[:, _BOX_FACES]                               # (P, 6, 4, 3)
        c, s = np.cos(arr[:, 2]), np.sin(arr[:, 2])
        n = np.zeros((len(parts), 6, 3))
        n[..., 0] = c[:, None] * _BOX_NORMALS[:, 0] - s[:, None] * _BOX_NORMALS[:, 1]
        n[..., 1] = s[:, None] * _BOX_NORMALS[:, 0] + c[:, None] * _BOX_NORMALS[:, 1]
        n[..., 2] = _BOX_NORMALS[:, 2]
        part_rgb = np.array([p.rgb for p in parts], float)
        # Sub-order of parts inside an item: far to near by 3D distance of the part centre.
        centre3 = np.stack([arr[:, 0], arr[:, 1], 0.5 * (arr[:, 5] + arr[:, 6])], 1)
        part_dist = np.linalg.norm(centre3 - np.array([*eye_world, EYE_Z_M]), axis=1)
        quad_list.append(q.reshape(-1, 4, 3))
        normal_list.append(n.reshape(-1, 3))
        rgb_list.append(np.repeat(part_rgb, 6, 0) * shade(n.reshape(-1, 3))[:, None])
        emis_list.append(np.zeros(6 * len(parts), bool))
        item_list.append(np.repeat([p.item for p in parts], 6))
        sub_list.append(np.repeat(-part_dist, 6))
        for b in parts:
            if b.lidar:
                items.lidar_boxes.append((b.x, b.y, b.yaw, b.length, b.width, b.z0, b.z1, b.reflect))
    if decals:  # one vectorised pass; a decal is 1 quad (rectangle) or 3 (octagon)
        counts = [len(d[0]) for d in decals]
        d_normal = np.array([d[1] for d in decals])
        d_emissive = np.repeat(np.array([d[3] for d in decals]), counts)
        base = np.repeat(np.array([d[2] for d in decals], float), counts, 0)
        shaded = base * np.repeat(shade(d_normal), counts)[:, None]
        quad_list.append(np.concatenate([d[0] for d in decals]))
        normal_list.append(np.repeat(d_normal, counts, 0))
        rgb_list.append(np.where(d_emissive[:, None], base, shaded))
        emis_list.append(d_emissive)
        item_list.append(np.repeat([d[4] for d in decals], counts))
        # Painted right after its parent part (the face it sits on).
        sub_list.append(np.repeat(-part_dist[np.array(items.decal_parent)] + 1e-3, counts))
    return quad_list, normal_list, rgb_list, emis_list, item_list, sub_list


def _building_quads(cache: StaticCache, ego_xy: np.ndarray, eye_world: np.ndarray, item_xy: np.ndarray,
                    night: bool, max_range_m: float, to_ego) -> tuple:
    """The buildings in range (walls and roofs prepared once per map) and each item's draw slot:
    (slot (items,), quads, normals, rgb, building rank per quad, window?, lit?, footprints ego)."""
    n_items = len(item_xy)
    slot = np.zeros(n_items, int)
    b_quads, b_normals, b_rgb, bidx, buildings_ego = [], [], [], np.zeros(0, int), []
    b_window = b_lit = np.zeros(0, bool)
    if not cache.n_buildings:
        return slot, b_quads, b_normals, b_rgb, bidx, b_window, b_lit, buildings_ego
    in_range = np.linalg.norm(cache.b_centre - ego_xy, axis=1) - cache.b_radius < max_range_m
    first = cache.edge_starts[:-1]
    # Distance from the eye to each footprint's nearest boundary point.
    ab = cache.edge_b - cache.edge_a
    t = np.clip(np.einsum("ed,ed->e", eye_world - cache.edge_a, ab) / np.einsum("ed,ed->e", ab, ab), 0.0, 1.0)
    near_d = np.minimum.reduceat(np.linalg.norm(cache.edge_a + t[:, None] * ab - eye_world, axis=1), first)
    kept = np.flatnonzero(in_range)
    # Draw rank of the kept buildings: far to near.
    b_rank = np.full(cache.n_buildings, -1)
    b_rank[kept[np.argsort(-near_d[kept], kind="stable")]] = np.arange(len(kept))
    slot[:] = len(kept)
    facing = np.einsum("ed,ed->e", eye_world - cache.edge_a, cache.edge_n) > 0   # walls the eye sees
    if n_items and len(kept):
        # (items, edges): is the item behind that edge's line, or is the edge unseen?
        side = item_xy @ cache.edge_n.T - np.einsum("ed,ed->e", cache.edge_a, cache.edge_n)[None]
        ok = (side < 0) | ~facing[None]
        behind = np.logical_and.reduceat(ok, first, axis=1)               # (items, buildings)
        behind &= (np.logical_or.reduceat(facing, first) & in_range)[None]
        slot = np.where(behind, b_rank[None], len(kept)).min(axis=1)
    sel = in_range[cache.b_quad_building]
    b_quads, b_normals = [cache.b_quads[sel]], [cache.b_normals[sel]]
    b_rgb = [(cache.b_rgb_night if night else cache.b_rgb)[sel]]
    b_window, b_lit = cache.b_window[sel], cache.b_window_lit[sel]
    bidx = b_rank[cache.b_quad_building[sel]]
    verts_ego = to_ego(cache.edge_a)                 # every footprint vertex, one transform
    es = cache.edge_starts
    buildings_ego = [(verts_ego[es[k]:es[k + 1]], float(cache.heights[k])) for k in kept]
    return slot, b_quads, b_normals, b_rgb, bidx, b_window, b_lit, buildings_ego
