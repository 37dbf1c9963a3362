"""Drawing for people: top-down views of the world and animations of a drive.

Top-down functions (this section) only read `Scene` objects. Other sections (the
safety mind map, attention maps) are added below by their owners; keep each section
self-contained.
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.collections import PolyCollection  # noqa: E402

from interfuser_lite.world.geometry import box_corners  # noqa: E402
from interfuser_lite.world.scene import BICYCLE, GREEN, PEDESTRIAN, RED, TRUCK, YELLOW, Scene, StaticMap  # noqa: E402

# ---------------------------------------------------------------------------------------------
# Top-down view of the world
# ---------------------------------------------------------------------------------------------
GROUND_RGB = (0.42, 0.55, 0.36)
ROAD_RGB = (0.30, 0.30, 0.32)
SIDEWALK_RGB = (0.70, 0.68, 0.64)
MARKING_RGB = (0.95, 0.95, 0.92)
LIGHT_RGB = {GREEN: (0.1, 0.85, 0.2), YELLOW: (1.0, 0.8, 0.1), RED: (0.95, 0.1, 0.1)}
KIND_RGB = {PEDESTRIAN: (0.95, 0.35, 0.2), BICYCLE: (0.2, 0.75, 0.9), TRUCK: (0.55, 0.45, 0.85)}
CAR_RGB = (0.2, 0.45, 0.95)
PARKED_RGB = (0.45, 0.45, 0.5)
EGO_RGB = (1.0, 0.82, 0.1)
ROUTE_RGB = (0.2, 0.9, 1.0)


def draw_static(static: StaticMap, ax: plt.Axes) -> None:
    """Ground, road, sidewalks, crosswalks, markings and buildings of a town onto ax (world frame)."""
    ax.set_facecolor(GROUND_RGB)
    ax.add_collection(PolyCollection(static.road, facecolors=[ROAD_RGB], edgecolors="none", zorder=1))
    ax.add_collection(PolyCollection(static.sidewalks, facecolors=[SIDEWALK_RGB], edgecolors="none", zorder=2))
    if static.crosswalks:
        ax.add_collection(PolyCollection(static.crosswalks, facecolors=[MARKING_RGB], edgecolors="none", zorder=3))
    if static.lane_markings:
        ax.add_collection(PolyCollection(static.lane_markings, facecolors=[MARKING_RGB], edgecolors="none", zorder=3))
    if static.buildings:
        ax.add_collection(PolyCollection([b.footprint for b in static.buildings],
                                         facecolors=[np.array(b.color) / 255 for b in static.buildings],
                                         edgecolors=(0.2, 0.2, 0.2), linewidths=0.3, zorder=4))
    ax.set_aspect("equal")


def draw_dynamic(scene: Scene, ax: plt.Axes, route: bool = True) -> list:
    """Actors, ego, lights, route ahead; returns the artists (to remove them for the next frame)."""
    artists = []
    boxes, colors = [], []
    for a in scene.actors:
        boxes.append(box_corners(a.x, a.y, a.yaw_rad, a.length, a.width))
        colors.append(PARKED_RGB if a.parked else KIND_RGB.get(a.kind, CAR_RGB))
    e = scene.ego
    boxes.append(box_corners(e.x, e.y, e.yaw_rad, e.length, e.width))
    colors.append(EGO_RGB)
    if route and len(scene.route_path) > 1:
        (ln,) = ax.plot(scene.route_path[:, 0], scene.route_path[:, 1], color=ROUTE_RGB, lw=1.2, alpha=0.8, zorder=5)
        artists.append(ln)
        if len(scene.goal_points):
            artists.append(ax.scatter(scene.goal_points[:, 0], scene.goal_points[:, 1], s=12, c=[ROUTE_RGB],
                                      marker="x", zorder=6))
    pc = PolyCollection(boxes, facecolors=colors, edgecolors="k", linewidths=0.4, zorder=7)
    ax.add_collection(pc)
    artists.append(pc)
    if scene.lights:
        xy = np.array([[h.x, h.y] for h in scene.lights])
        artists.append(ax.scatter(xy[:, 0], xy[:, 1], s=14, c=[LIGHT_RGB[h.state] for h in scene.lights],
                                  edgecolors="k", linewidths=0.4, zorder=8))
    if scene.stop_signs:
        xy = np.array([[s.x, s.y] for s in scene.stop_signs])
        artists.append(ax.scatter(xy[:, 0], xy[:, 1], s=16, c="red", marker="8", edgecolors="w",
                                  linewidths=0.5, zorder=8))
    return artists


def draw_topdown(scene: Scene, ax: plt.Axes | None = None, view_m: float | None = 60.0,
                 title: str | None = None) -> plt.Axes:
    """Top-down view of a scene. view_m: half size of the window around the ego [m]
    (None: the whole town). Returns the axes."""
    if ax is None:
        _fig, ax = plt.subplots(figsize=(6, 6))
    draw_static(scene.static, ax)
    draw_dynamic(scene, ax)
    _frame(ax, scene, view_m)
    ax.set_title(title or f"t = {scene.t_s:.1f} s, v = {scene.ego.speed_mps:.1f} m/s", fontsize=9)
    return ax


def _frame(ax: plt.Axes, scene: Scene, view_m: float | None) -> None:
    if view_m is None:
        x0, y0, x1, y1 = scene.static.bounds
    else:
        x0, y0, x1, y1 = scene.ego.x - view_m, scene.ego.y - view_m, scene.ego.x + view_m, scene.ego.y + view_m
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_xticks([])
    ax.set_yticks([])


def animate_drive(scenes: Sequence[Scene], path: str | Path, fps: int = 10, view_m: float = 45.0,
                  captions: Sequence[str] | None = None, dpi: int = 80) -> Path:
    """Write a top-down GIF of a drive (one frame per scene) with matplotlib's PillowWriter."""
    from matplotlib.animation import FuncAnimation, PillowWriter

    if not scenes:
        raise ValueError("animate_drive needs at least one scene")
    path = Path(path)
    fig, ax = plt.subplots(figsize=(5, 5))
    draw_static(scenes[0].static, ax)
    state: dict = {"artists": []}

    def update(k: int):
        for art in state["artists"]:
            art.remove()
        sc = scenes[k]
        state["artists"] = draw_dynamic(sc, ax)
        _frame(ax, sc, view_m)
        cap = captions[k] if captions is not None else ""
        ax.set_title(f"t = {sc.t_s:5.1f} s  v = {sc.ego.speed_mps:4.1f} m/s  {cap}", fontsize=8)
        return state["artists"]

    anim = FuncAnimation(fig, update, frames=len(scenes), blit=False)
    tmp = path.with_name(path.stem + ".tmp" + path.suffix)
    anim.save(str(tmp), writer=PillowWriter(fps=fps), dpi=dpi)
    plt.close(fig)
    os.replace(tmp, path)
    return path


def save_figure(fig: plt.Figure, path: str | Path, dpi: int = 110) -> Path:
    """Save a figure atomically (tmp + os.replace)."""
    path = Path(path)
    tmp = path.with_name(path.stem + ".tmp" + path.suffix)
    fig.savefig(tmp, dpi=dpi, bbox_inches="tight")
    os.replace(tmp, path)
    return path
