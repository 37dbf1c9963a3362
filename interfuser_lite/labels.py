"""Labels from privileged state: waypoints, goal, speed, object density map, traffic rules.

docs/DESIGN.md section 3. Every label is computed from a `world.scene.Scene` (the simulator's
privileged snapshot), so the same function labels a saved frame and serves as the
"oracle perception" of the safety controller (`oracle_perception`).

Frames (defined in `world/geometry.py`): the ego frame has its origin at the ego's centre
on the ground, x forward, y left [m]. Every label below is in the ego frame.

Density map M, (20, 20, 7) float32, cells of 1 m (docs/DESIGN.md section 3):
- row i has its centre 17.5 - i m ahead (row 0 is the far edge, as in the BEV image),
- column j has its centre j - 9.5 m to the RIGHT, i.e. y_ego = 9.5 - j (column 0 is the
  left edge, as in the BEV image),
so the grid spans x in [-2, 18] m and y in [-10, 10] m. Channels, in SI units:

    0 probability   sqrt(0.5 / max(0.5, d)), d = cell centre to actor centre [m]; 0 = empty
    1 offset_x      actor centre - cell centre, forward [m]
    2 offset_y      actor centre - cell centre, left [m]
    3 heading       actor yaw - ego yaw [rad], wrapped to [-pi, pi)
    4 half_length   half of the actor's TRUE length [m] (not the enlarged one)
    5 half_width    half of the actor's TRUE width [m]
    6 speed         actor speed along its heading [m/s]

Which actors: every vehicle (cars and trucks, parked ones included: a parked car is an
obstacle the controller must not hit), bicycle and pedestrian. Pedestrian and bicycle
footprints are enlarged x1.5 (length and width) before testing coverage, so a small
actor still lights up a few cells. A cell is covered when at least 5 % of its area lies
inside the (enlarged) footprint, estimated with a 5 x 5 grid of sample points per cell
(so at least 2 of 25 points); a cell covered by several actors takes the nearest one
(by centre distance). Empty cells are all zeros.

Normalisation for the model (`DENSITY_META_SCALE`): channel c is divided by
DENSITY_META_SCALE[c]; probability 1, offsets 1 m, heading pi rad, half-length 2.5 m,
half-width 1 m, speed 5 m/s - so every meta channel of a typical actor is O(1).

Traffic labels (3,) float32 in {0, 1}:
- light_not_green: the light controlling the ego's lane is red or yellow AND its stop
  line is within LIGHT_LABEL_RANGE_M = 15 m along the route. The controller brakes as
  soon as this label fires (safety_controller.TrafficRules), so the range decides where the car
  comes to rest: 15 m leaves room to stop from 6.5 m/s at a comfortable 2 m/s^2 (10.6 m)
  without halting half a block early;
- stop_sign_ahead: a stop sign ahead on the route not yet served, its stop line within
  STOP_SIGN_LABEL_RANGE_M = 10 m along the route;
- in_junction: the ego's centre is inside a junction area.
"""
from __future__ import annotations

import numpy as np

from interfuser_lite.world.geometry import world_to_ego, wrap_angle
from interfuser_lite.world.scene import BICYCLE, CAR, PEDESTRIAN, RED, TRUCK, YELLOW, Scene

# Waypoints (docs/DESIGN.md section 3).
NUM_WAYPOINTS = 10                 # L
WAYPOINT_SPACING_M = 2.0           # [m] arc length between consecutive waypoints
PROJECTION_WINDOW_M = 60.0         # [m] the ego is projected onto the first 60 m of the
                                   # route only, so a route that loops back past the ego
                                   # later never captures the projection

# Density map grid (docs/DESIGN.md section 3); row/column conventions in the module docstring.
GRID_SIZE = 20                     # R: cells per side
CELL_M = 1.0                       # [m] cell side
GRID_AHEAD_M = 18.0                # [m] far edge of row 0
GRID_HALF_WIDTH_M = 10.0           # [m] each side of the ego
DENSITY_CHANNELS = 7
SMALL_FOOTPRINT_SCALE = 1.5        # pedestrians and bicycles enlarged x1.5 (docs/DESIGN.md section 3)
MIN_COVERAGE = 0.05                # a cell needs >= 5 % of its area inside the footprint
COVERAGE_SAMPLES = 5               # 5 x 5 sample points per cell estimate the coverage
PROB_RADIUS_M = 0.5                # probability 1 within 0.5 m of the actor centre
DENSITY_KINDS = (CAR, TRUCK, BICYCLE, PEDESTRIAN)
SMALL_KINDS = (BICYCLE, PEDESTRIAN)

SAME_OBJECT_M = 0.3                # [m] positive cells whose stored actor centres are closer are one object

# Meta-channel scales: normalised = SI / scale (channel 0, the probability, is unscaled).
DENSITY_META_SCALE = np.array([1.0, 1.0, 1.0, np.pi, 2.5, 1.0, 5.0], dtype=np.float32)
DENSITY_CHANNEL_NAMES = ("probability", "offset_x_m", "offset_y_m", "heading_rad",
                         "half_length_m", "half_width_m", "speed_mps")

# Traffic labels.
TRAFFIC_NAMES = ("light_not_green", "stop_sign_ahead", "in_junction")
LIGHT_LABEL_RANGE_M = 15.0         # [m] a red/yellow light counts when its stop line is this near
STOP_SIGN_LABEL_RANGE_M = 10.0     # [m] an unserved stop sign counts when its stop line is this near


def cell_centres() -> np.ndarray:
    """(20, 20, 2) [m] ego frame: centre (x forward, y left) of cell (row i, column j)."""
    i = np.arange(GRID_SIZE)
    x = GRID_AHEAD_M - CELL_M * (i + 0.5)          # row i: 17.5 - i ahead
    y = GRID_HALF_WIDTH_M - CELL_M * (i + 0.5)     # column j: 9.5 - j left (j - 9.5 right)
    xx, yy = np.meshgrid(x, y, indexing="ij")      # (R, R): rows vary x, columns vary y
    return np.stack([xx, yy], axis=-1)


def _sample_points() -> np.ndarray:
    """(R*R, S*S, 2) [m] ego frame: S x S sample points inside every cell, row-major cells."""
    s = (np.arange(COVERAGE_SAMPLES) + 0.5) / COVERAGE_SAMPLES - 0.5   # cell-relative, in (-0.5, 0.5)
    du, dv = np.meshgrid(s * CELL_M, s * CELL_M, indexing="ij")
    offsets = np.stack([du.ravel(), dv.ravel()], axis=-1)              # (S*S, 2)
    return cell_centres().reshape(-1, 1, 2) + offsets[None]


_CELL_CENTRES = cell_centres().reshape(-1, 2)     # (400, 2)
_SAMPLES = _sample_points()                        # (400, 25, 2)


# ----------------------------------------------------------------------------- waypoints
def _clean_path(path: np.ndarray) -> np.ndarray:
    """Drop consecutive duplicate points so every segment has a length."""
    if len(path) < 2:
        return path
    keep = np.ones(len(path), dtype=bool)
    keep[1:] = np.linalg.norm(np.diff(path, axis=0), axis=1) > 1e-6
    return path[keep]


def project_onto_path(path: np.ndarray, point: np.ndarray,
                      window_m: float = PROJECTION_WINDOW_M) -> float:
    """Arc length [m] along `path` (N, 2) of the closest point to `point` (2,).

    Only segments starting within the first `window_m` metres of the path are searched.
    """
    seg = np.diff(path, axis=0)                                    # (N-1, 2)
    seg_len = np.linalg.norm(seg, axis=1)
    cum = np.concatenate([[0.0], np.cumsum(seg_len)])              # (N,)
    n = max(1, int(np.searchsorted(cum, window_m, side="right")))  # segments in the window
    seg, seg_len, start = seg[:n], seg_len[:n], path[:-1][:n]
    t = np.clip(np.einsum("ij,ij->i", point - start, seg) / seg_len**2, 0.0, 1.0)
    closest = start + t[:, None] * seg
    k = int(np.argmin(np.linalg.norm(closest - point, axis=1)))
    return float(cum[k] + t[k] * seg_len[k])


def points_along(path: np.ndarray, arc_m: np.ndarray) -> np.ndarray:
    """Points (K, 2) at arc lengths `arc_m` (K,) along `path` (N >= 2, 2).

    Beyond the last point the path is extended straight along its last segment (the
    route ends; the car is asked to keep its heading), before the first it is clamped.
    """
    seg_len = np.linalg.norm(np.diff(path, axis=0), axis=1)
    cum = np.concatenate([[0.0], np.cumsum(seg_len)])
    arc = np.maximum(np.asarray(arc_m, dtype=np.float64), 0.0)
    out = np.stack([np.interp(arc, cum, path[:, 0]), np.interp(arc, cum, path[:, 1])], axis=-1)
    beyond = arc > cum[-1]
    if beyond.any():
        direction = (path[-1] - path[-2]) / seg_len[-1]
        out[beyond] = path[-1] + (arc[beyond] - cum[-1])[:, None] * direction
    return out


def waypoints_ego(route_path_world: np.ndarray, ego_xy: np.ndarray, ego_yaw_rad: float,
                  num: int = NUM_WAYPOINTS, spacing_m: float = WAYPOINT_SPACING_M) -> np.ndarray:
    """Waypoints (num, 2) [m] ego frame at arc lengths spacing, 2*spacing, ... along the route.

    Arc lengths are measured from the ego's projection onto `route_path_world` (N, 2) [m]
    world. With fewer than two route points the path is taken to run from the ego
    through the one point (or straight ahead when there is none).
    """
    path = np.asarray(route_path_world, dtype=np.float64).reshape(-1, 2)
    path = world_to_ego(path, ego_xy, ego_yaw_rad) if len(path) else path
    path = _clean_path(path)
    if len(path) == 0:
        path = np.array([[0.0, 0.0], [1.0, 0.0]])
    elif len(path) == 1:
        path = _clean_path(np.concatenate([np.zeros((1, 2)), path]))
        if len(path) == 1:
            path = np.array([[0.0, 0.0], [1.0, 0.0]])
    s0 = project_onto_path(path, np.zeros(2))
    arc = s0 + spacing_m * np.arange(1, num + 1)
    return points_along(path, arc).astype(np.float32)


# ----------------------------------------------------------------------------- density map
def density_map(scene: Scene) -> np.ndarray:
    """Object density map (20, 20, 7) float32 in SI units, ego frame (module docstring)."""
    ego = scene.ego
    actors = [a for a in scene.actors if a.kind in DENSITY_KINDS and a.actor_id != ego.actor_id]
    out = np.zeros((GRID_SIZE, GRID_SIZE, DENSITY_CHANNELS), dtype=np.float32)
    if not actors:
        return out
    xy = world_to_ego(np.array([[a.x, a.y] for a in actors]), ego.xy, ego.yaw_rad)   # (K, 2)
    yaw = np.array([a.yaw_rad for a in actors]) - ego.yaw_rad                        # (K,)
    length = np.array([a.length for a in actors])
    width = np.array([a.width for a in actors])
    small = np.array([a.kind in SMALL_KINDS for a in actors])
    scale = np.where(small, SMALL_FOOTPRINT_SCALE, 1.0)
    hl, hw = 0.5 * length * scale, 0.5 * width * scale                               # enlarged

    # Cheap reject: actors whose bounding circle misses the grid rectangle entirely.
    radius = np.hypot(hl, hw)
    near = ((xy[:, 0] + radius > GRID_AHEAD_M - GRID_SIZE * CELL_M) & (xy[:, 0] - radius < GRID_AHEAD_M)
            & (np.abs(xy[:, 1]) - radius < GRID_HALF_WIDTH_M))
    if not near.any():
        return out
    idx = np.flatnonzero(near)
    xy, yaw, hl, hw = xy[idx], yaw[idx], hl[idx], hw[idx]

    # Sample points into each actor's box frame: (K, 400, 25) along / across its heading.
    d = _SAMPLES[None] - xy[:, None, None, :]
    c, s = np.cos(yaw)[:, None, None], np.sin(yaw)[:, None, None]
    along = c * d[..., 0] + s * d[..., 1]
    across = -s * d[..., 0] + c * d[..., 1]
    inside = (np.abs(along) <= hl[:, None, None]) & (np.abs(across) <= hw[:, None, None])
    covered = inside.mean(axis=-1) >= MIN_COVERAGE                       # (K, 400)

    dist = np.linalg.norm(_CELL_CENTRES[None] - xy[:, None, :], axis=-1)   # (K, 400)
    dist = np.where(covered, dist, np.inf)
    owner = np.argmin(dist, axis=0)                                        # (400,)
    cells = np.flatnonzero(np.isfinite(dist[owner, np.arange(dist.shape[1])]))
    if len(cells) == 0:
        return out
    k = owner[cells]
    flat = out.reshape(-1, DENSITY_CHANNELS)
    d_k = dist[k, cells]
    flat[cells, 0] = np.sqrt(PROB_RADIUS_M / np.maximum(PROB_RADIUS_M, d_k))
    flat[cells, 1:3] = xy[k] - _CELL_CENTRES[cells]
    flat[cells, 3] = wrap_angle(yaw[k])
    flat[cells, 4] = 0.5 * length[idx][k]
    flat[cells, 5] = 0.5 * width[idx][k]
    flat[cells, 6] = np.array([actors[i].speed_mps for i in idx])[k]
    return out


def density_objects(density_si: np.ndarray, min_prob: float = 0.0, tol_m: float = SAME_OBJECT_M) -> list[dict]:
    """The distinct objects a ground-truth density map (20, 20, 7) SI describes, ego frame [m, rad, m/s]:
    [{"x", "y", "heading", "half_length", "half_width", "speed"}], in row-major order of their first cell.

    Every cell with prob > min_prob stores its actor's centre as cell centre + offset
    (`density_map`: a cell belongs to one actor), so the cells of one actor agree to float32
    precision (measured: within 3e-7 m on the sample and minitown-val) and two actors' centres
    are metres apart (at least 2.2 m there): centres closer than `tol_m` are one object. A
    distance rule, not equal rounded keys: rounding to a grid can split one actor whose
    centre lies on a rounding boundary. The meta channels are those of the object's first cell.
    """
    occ = density_si[..., 0] > min_prob
    centres = cell_centres()[occ] + density_si[occ][:, 1:3]     # (K, 2) [m]
    objects: list[dict] = []
    for (x, y), m in zip(centres, density_si[occ]):
        if not any(np.hypot(x - o["x"], y - o["y"]) < tol_m for o in objects):
            objects.append({"x": float(x), "y": float(y), "heading": float(m[3]), "half_length": float(m[4]),
                            "half_width": float(m[5]), "speed": float(m[6])})
    return objects


def normalize_density(density_si):
    """SI density map (..., 7) -> model units: channel c divided by DENSITY_META_SCALE[c].

    Works on numpy arrays and torch tensors (returns the same kind).
    """
    return density_si / _scale_like(density_si)


def denormalize_density(density_norm):
    """Model-unit density map (..., 7) -> SI units (inverse of `normalize_density`)."""
    return density_norm * _scale_like(density_norm)


def _scale_like(x):
    if isinstance(x, np.ndarray):
        return DENSITY_META_SCALE.astype(x.dtype, copy=False)
    import torch  # only when a tensor is passed: labels must not need torch

    if isinstance(x, torch.Tensor):
        return torch.as_tensor(DENSITY_META_SCALE, dtype=x.dtype, device=x.device)
    raise TypeError(f"expected a numpy array or torch tensor of shape (..., 7), got {type(x).__name__}")


# ----------------------------------------------------------------------------- traffic, goal
def traffic_labels(scene: Scene) -> np.ndarray:
    """(3,) float32 in {0, 1}: [light_not_green, stop_sign_ahead, in_junction] (module docstring)."""
    t = scene.ego_traffic
    light = t.light_state in (RED, YELLOW) and t.light_distance_m <= LIGHT_LABEL_RANGE_M
    stop = bool(t.stop_sign_ahead) and t.stop_sign_distance_m <= STOP_SIGN_LABEL_RANGE_M
    return np.array([light, stop, bool(t.in_junction)], dtype=np.float32)


def select_goals(goal_points_world: np.ndarray, ego_xy: np.ndarray, lookahead_m: float = 0.0,
                 n: int = 1) -> np.ndarray | None:
    """(n, 2) [m] world: the target point among the goal points not yet reached (M, 2), in route
    order, and the n - 1 goals after it (the last goal repeated where the route ends); None when M = 0.

    The target is the first goal at least `lookahead_m` from the ego (straight-line distance, as a
    leaderboard agent's route planner measures it from GPS), else the last one. lookahead_m = 0
    gives the next goal, the paper's target point. A look-ahead as long as the waypoint horizon
    (20 m) shows the junction's exit, and so its turn, before the plan enters the junction; so does
    the goal after the target (n = 2), with the target kept where the paper has it (docs/DESIGN.md
    section 3).
    """
    goals = np.asarray(goal_points_world, dtype=np.float64).reshape(-1, 2)
    if len(goals) == 0:
        return None
    far = np.flatnonzero(np.hypot(*(goals - np.asarray(ego_xy, dtype=np.float64)).T) >= lookahead_m)
    first = far[0] if len(far) else len(goals) - 1
    return goals[np.minimum(first + np.arange(n), len(goals) - 1)]


def select_goal(goal_points_world: np.ndarray, ego_xy: np.ndarray, lookahead_m: float = 0.0) -> np.ndarray | None:
    """(2,) [m] world: the target point (select_goals' first row); None when there is no goal."""
    goals = select_goals(goal_points_world, ego_xy, lookahead_m)
    return None if goals is None else goals[0]


def goals_ego(scene: Scene, lookahead_m: float = 0.0, n: int = 1) -> np.ndarray:
    """(n, 2) float32 [m] ego frame: the target point and the n - 1 goals after it (select_goals)
    among the goals not yet reached.

    After the last goal is reached the end of the dense route stands in; with no route
    left at all the goal is the ego itself (0, 0).
    """
    goals = select_goals(scene.goal_points, scene.ego.xy, lookahead_m, n)
    if goals is None and len(scene.route_path):
        goals = np.repeat(np.asarray(scene.route_path[-1], dtype=np.float64)[None], n, axis=0)
    if goals is None:
        return np.zeros((n, 2), dtype=np.float32)
    return world_to_ego(goals, scene.ego.xy, scene.ego.yaw_rad).astype(np.float32).reshape(n, 2)


def goal_ego(scene: Scene, lookahead_m: float = 0.0) -> np.ndarray:
    """(2,) float32 [m] ego frame: the target point (goals_ego's first row)."""
    return goals_ego(scene, lookahead_m)[0]


def make_labels(scene: Scene, goal_lookahead_m: float = 0.0) -> dict[str, np.ndarray]:
    """All labels of one frame, ego frame, SI units (module docstring); the goal by select_goal.

    Returns {"waypoints": (10, 2) float32 [m], "goal": (2,) float32 [m], "goal_next": (2,)
    float32 [m] (the goal after it, an input of ModelConfig.goal_points = 2), "speed": () float32
    [m/s], "density_map": (20, 20, 7) float32 SI, "traffic": (3,) float32 {0, 1}}.
    """
    ego = scene.ego
    goal, goal_next = goals_ego(scene, goal_lookahead_m, 2)
    return {
        "waypoints": waypoints_ego(scene.route_path, ego.xy, ego.yaw_rad),
        "goal": goal,
        "goal_next": goal_next,
        "speed": np.float32(ego.speed_mps),
        "density_map": density_map(scene),
        "traffic": traffic_labels(scene),
    }


def oracle_perception(scene: Scene) -> dict[str, np.ndarray]:
    """What a perfect perception module would output: the ground-truth density map (SI
    units) and traffic labels of `scene` - the "oracle" input of the safety controller."""
    return {"density_map": density_map(scene), "traffic": traffic_labels(scene)}
