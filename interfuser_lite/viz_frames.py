"""The contact sheet of one data set frame (docs/DESIGN.md section 3; owner: data/): the three
cameras, the focus view, the LiDAR BEV with the density map and waypoints over it, and the labels
as text. Part of viz (it draws): imported inside a function by whoever saves one.
"""
from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from interfuser_lite.atomic import atomic_path
from interfuser_lite.viz import ego_to_plot
from interfuser_lite.world.vehicle import EGO_LENGTH_M, EGO_WIDTH_M


def contact_sheet(frame: dict[str, np.ndarray], path: str | Path | None = None, title: str | None = None):
    """Draw one frame: the three cameras, the focus view, the LiDAR BEV with the density
    map and waypoints over it. `frame`: a dict as `load_frame` returns (raw images when
    the set has them, else the model crops). Saves a PNG at `path` (atomically) when
    given; returns the matplotlib figure.
    """
    def image(key_raw: str, key_crop: str) -> np.ndarray:
        return frame[key_raw] if key_raw in frame else np.transpose(frame[key_crop], (1, 2, 0))

    fig = plt.figure(figsize=(13, 7.2), dpi=80)
    gs = fig.add_gridspec(2, 4, height_ratios=[1, 1.35])
    for col, (raw_key, crop_key, name) in enumerate(
            [("rgb_left", "left", "left (yaw +60)"), ("rgb_front", "front", "front"),
             ("rgb_right", "right", "right (yaw -60)")]):
        ax = fig.add_subplot(gs[0, col])
        ax.imshow(image(raw_key, crop_key))
        ax.set_title(name, fontsize=9)
        ax.axis("off")
    ax = fig.add_subplot(gs[0, 3])
    ax.imshow(np.transpose(frame["focus"], (1, 2, 0)))
    ax.set_title("focus (centre 64 px of front)", fontsize=9)
    ax.axis("off")

    _bev_panel(fig.add_subplot(gs[1, :2]), frame)
    _text_panel(fig.add_subplot(gs[1, 2:]), frame, title)
    fig.tight_layout()
    if path is not None:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        with atomic_path(path, keep_suffix=True) as tmp:   # savefig picks the format from the suffix
            fig.savefig(tmp, metadata={"Software": None})
        plt.close(fig)
    return fig


def _bev_panel(ax: plt.Axes, frame: dict[str, np.ndarray]) -> None:
    """The LiDAR BEV (below/above the split as green/red, forward up, metres to the right across) with
    the density map's cells (cyan), its objects (white boxes), the ego (gold), the waypoints and the goal."""
    from matplotlib.patches import Polygon

    from interfuser_lite import labels
    from interfuser_lite.bev import BevGrid, counts_to_histogram
    from interfuser_lite.labels import density_objects
    from interfuser_lite.world.geometry import box_corners

    grid = BevGrid(cell_m=28.0 / frame["lidar_counts"].shape[-1])
    hist = counts_to_histogram(frame["lidar_counts"])
    rgb = np.stack([hist[1], hist[0] * 0.6, np.zeros_like(hist[0])], axis=-1).clip(0, 1)
    ax.imshow(rgb, extent=grid.extent, interpolation="nearest")
    dm = frame["density_map"]
    half = labels.GRID_HALF_WIDTH_M
    near = labels.GRID_AHEAD_M - labels.GRID_SIZE * labels.CELL_M
    overlay = np.zeros((*dm.shape[:2], 4))
    overlay[..., :3] = (0.1, 0.75, 1.0)                 # cyan cells, opacity = probability
    overlay[..., 3] = 0.5 * dm[..., 0]
    ax.imshow(overlay, extent=(-half, half, near, labels.GRID_AHEAD_M), interpolation="nearest")
    ax.add_patch(plt.Rectangle((-half, near), 2 * half, labels.GRID_SIZE * labels.CELL_M, fill=False,
                               ec="cyan", lw=0.8, ls="--"))
    for o in density_objects(dm):
        c = box_corners(o["x"], o["y"], o["heading"], 2 * o["half_length"], 2 * o["half_width"])
        ax.add_patch(Polygon(ego_to_plot(c), closed=True, fill=False, ec="white", lw=1.2))
    ego = box_corners(0.0, 0.0, 0.0, EGO_LENGTH_M, EGO_WIDTH_M)   # the ego's own footprint (1.9 m wide)
    ax.add_patch(Polygon(ego_to_plot(ego), closed=True, fc="gold", ec="k", lw=0.5))
    ax.plot(*ego_to_plot(frame["waypoints"]).T, "o-", color="dodgerblue", ms=3, lw=1)
    g = frame["goal"]
    if abs(g[1]) <= grid.half_width_m and -2 <= g[0] <= grid.ahead_m:
        ax.plot(*ego_to_plot(g).T, "*", color="magenta", ms=10)
    ax.set_xlim(-grid.half_width_m, grid.half_width_m)
    ax.set_ylim(-2.5, grid.ahead_m)
    ax.set_facecolor("black")
    ax.set_xlabel("metres to the right")
    ax.set_ylabel("metres ahead")
    ax.set_title("LiDAR BEV (red: above split, green: below); density map (cyan), objects, waypoints", fontsize=9)


def _text_panel(ax: plt.Axes, frame: dict[str, np.ndarray], title: str | None) -> None:
    """The frame's place, time, speed, goal, traffic labels and the density map's objects, as text."""
    from interfuser_lite import labels
    from interfuser_lite.labels import density_objects

    dm = frame["density_map"]
    g = frame["goal"]
    ax.axis("off")
    t = frame["traffic"]
    lines = [title or "",
             f"town {frame.get('town', '?')}  route {frame.get('route', '?')}  weather {frame.get('weather', '?')}",
             f"t = {float(frame['t_s']):.1f} s   speed = {float(frame['speed']):.2f} m/s",
             f"goal (ego) = ({g[0]:.1f}, {g[1]:.1f}) m",
             "traffic: " + ", ".join(f"{n}={int(v)}" for n, v in zip(labels.TRAFFIC_NAMES, t)),
             f"density map: {int((dm[..., 0] > 0).sum())} occupied cells, {len(density_objects(dm))} objects",
             "objects (ego frame): x, y [m], heading [deg], speed [m/s]"]
    for o in density_objects(dm)[:10]:
        lines.append(f"   ({o['x']:5.1f}, {o['y']:5.1f})  {np.degrees(o['heading']):6.0f}  {o['speed']:4.1f}")
    ax.text(0.0, 1.0, "\n".join(lines), va="top", family="monospace", fontsize=9, transform=ax.transAxes)
