"""Drawing for people: top-down views of the world and animations of a drive.

Top-down functions (this section) only read `Scene` objects. Other sections (the
safety mind map, attention maps) are added below by their owners; keep each section
self-contained.
"""
from __future__ import annotations

from pathlib import Path
from typing import Sequence

# No matplotlib.use() here: a headless process falls back to Agg by itself, and forcing it
# would stop figures from showing inline in the lessons.
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.collections import PolyCollection

from interfuser_lite.atomic import atomic_path
from interfuser_lite.world.geometry import box_corners
from interfuser_lite.world.scene import BICYCLE, GREEN, PEDESTRIAN, RED, TRUCK, YELLOW, Scene, StaticMap
from interfuser_lite.world.vehicle import EGO_LENGTH_M, EGO_WIDTH_M


def ego_to_plot(xy: np.ndarray) -> np.ndarray:
    """Ego-frame points (..., 2) [m] (x forward, y left) -> plot coordinates (N, 2): horizontal =
    metres to the right (-y), vertical = metres ahead (x), as every bird's-eye picture here."""
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    return np.stack([-xy[:, 1], xy[:, 0]], axis=-1)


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
        # A thin edge keeps the 0.15 m markings visible in small renders (the drive GIF at 80 dpi).
        ax.add_collection(PolyCollection(static.lane_markings, facecolors=[MARKING_RGB], edgecolors=[MARKING_RGB],
                                         linewidths=0.4, zorder=3))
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

    return _save_gif(fig, update, len(scenes), path, fps, dpi)


def _save_gif(fig: plt.Figure, update, n_frames: int, path: Path, fps: float, dpi: int) -> Path:
    """Render `update(k)` for k < n_frames into a GIF at `path`, atomically; closes `fig`."""
    from matplotlib.animation import FuncAnimation, PillowWriter

    anim = FuncAnimation(fig, update, frames=n_frames, blit=False)
    with atomic_path(path, keep_suffix=True) as tmp:   # PIL picks the format from the suffix
        anim.save(str(tmp), writer=PillowWriter(fps=fps), dpi=dpi)
        plt.close(fig)
    return path


def save_figure(fig: plt.Figure, path: str | Path, dpi: int = 110) -> Path:
    """Save a figure atomically (tmp + os.replace)."""
    path = Path(path)
    with atomic_path(path, keep_suffix=True) as tmp:   # savefig picks the format from the suffix
        fig.savefig(tmp, dpi=dpi, bbox_inches="tight")
    return path


# ---------------------------------------------------------------------------------------------
# Training curves (docs/DESIGN.md section 5; owner: training/trainer.py)
# ---------------------------------------------------------------------------------------------
def plot_training_curves(history: dict, path: str | Path) -> None:
    """A run's curves.png: training loss per log interval, validation loss and metrics per epoch
    (`history` as in the trainer's checkpoints: {"train": [rows], "val": [entries]})."""
    fig, axes = plt.subplots(1, 3, figsize=(15, 4))
    steps = [r["step"] for r in history["train"]]
    ax = axes[0]
    for key, label in (("total", "total"), ("pt", "L_pt"), ("map", "L_map"), ("tf", "L_tf")):
        ax.plot(steps, [r[key] for r in history["train"]], label=f"train {label}")
    val = history["val"]
    if val:
        ax.plot([r["step"] for r in val], [r["total"] for r in val], "ko-", label="val total")
    ax.set_yscale("log")
    ax.set_xlabel("optimizer step")
    ax.set_title("loss (paper weights: 0.4 L_pt + 0.4 L_map + L_tf)")
    ax.legend(fontsize=8)
    if val:
        ep = [r["epoch"] for r in val]
        axes[1].plot(ep, [r["waypoint_l1_m"] for r in val], "o-", label="waypoint L1 [m]")
        axes[1].plot(ep, [r["waypoint_ade_m"] for r in val], "s-", label="waypoint L2 (ADE) [m]")
        axes[1].axhline(0.5, color="grey", ls="--", lw=1)
        axes[1].set_xlabel("epoch")
        axes[1].set_title("validation waypoint error")
        axes[1].legend(fontsize=8)
        for key in ("detection_f1", "detection_f1_merged", "detection_precision", "detection_recall",
                    "light_accuracy", "stop_accuracy", "junction_accuracy"):
            axes[2].plot(ep, [r[key] for r in val], "o-", label=key)
        axes[2].set_ylim(0, 1.02)
        axes[2].set_xlabel("epoch")
        axes[2].set_title("validation detection and traffic")
        axes[2].legend(fontsize=8)
    fig.subplots_adjust(left=0.05, right=0.98, bottom=0.13, top=0.9, wspace=0.25)  # (tight_layout is slow)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=90, format="png")
    plt.close(fig)


# ---------------------------------------------------------------------------------------------
# The safety mind map (docs/DESIGN.md section 8; owner: the safety controller, safety_controller.py / agent.py)
# ---------------------------------------------------------------------------------------------
MIND_BG_RGB = (0.05, 0.05, 0.08)
MIND_NOW_RGB = (1.0, 1.0, 1.0)          # detected objects now
MIND_FORECAST_RGB = (0.6, 0.6, 0.6)     # forecast at t0, t1, t2 (fainter further ahead)
MIND_WAYPOINT_RGB = (0.25, 0.55, 1.0)
MIND_SAFE_RGB = (0.2, 0.95, 0.3)
MIND_RANGE_M = (-4.0, 22.0, 12.0)       # [m] ego frame: x from, x to, |y| up to


def _box_polys(boxes: np.ndarray) -> list[np.ndarray]:
    return [ego_to_plot(box_corners(*b)) for b in np.asarray(boxes, dtype=np.float64).reshape(-1, 5)]


def draw_mind_map(record, ax: plt.Axes | None = None, ego_length: float = EGO_LENGTH_M, ego_width: float = EGO_WIDTH_M,
                  legend: bool = True) -> plt.Axes:
    """The BEV "safety mind map" of one controller step (a `safety_controller.StepRecord`), ego frame,
    forward up, ticks in metres: ego (yellow), detected objects now (white), their forecasts at t0,
    t1, t2 = 0.5, 1, 2 s (grey, fainter further ahead), the waypoints (blue), the safe distances s1',
    s2' along the path (green: the stretch free at t1; tick at s2'), the decision in the title and,
    with `legend`, a key below the axes.
    """
    from interfuser_lite.driving.safe_distance import sample_path

    if ax is None:
        _fig, ax = plt.subplots(figsize=(4, 4.5))
    x0, x1, half = MIND_RANGE_M
    ax.set_facecolor(MIND_BG_RGB)
    fc = record.forecast
    if fc is not None and len(fc.now):
        for k, (h, boxes) in enumerate(zip(fc.horizons_s, fc.boxes)):
            alpha = 0.75 - 0.2 * k
            ax.add_collection(PolyCollection(_box_polys(boxes), facecolors="none", edgecolors=[MIND_FORECAST_RGB],
                                             linewidths=0.9, alpha=max(alpha, 0.2), linestyles="--", zorder=3))
        ax.add_collection(PolyCollection(_box_polys(fc.now), facecolors=[MIND_NOW_RGB], edgecolors="none",
                                         alpha=0.9, zorder=4))
    ax.add_collection(PolyCollection(_box_polys(np.array([0.0, 0.0, 0.0, ego_length, ego_width])),
                                     facecolors=[EGO_RGB], edgecolors="none", zorder=5))
    wp = ego_to_plot(record.waypoints)
    ax.scatter(wp[:, 0], wp[:, 1], s=14, c=[MIND_WAYPOINT_RGB], zorder=6)
    s1p, s2p = record.s_prime
    if np.isfinite(s1p) and np.isfinite(s2p):
        arc, xy, _yaw = sample_path(record.waypoints)
        free = ego_to_plot(xy[arc <= s1p + 1e-9])
        if len(free) > 1:
            ax.plot(free[:, 0], free[:, 1], color=MIND_SAFE_RGB, lw=3, alpha=0.8, zorder=5.5)
        tick = ego_to_plot(xy[min(int(np.searchsorted(arc, s2p)), len(arc) - 1)])
        ax.scatter(tick[:, 0], tick[:, 1], marker="_", s=200, c=[MIND_SAFE_RGB], zorder=6)
        s_txt = f"s1'={s1p:.1f} s2'={s2p:.1f} m"
    else:
        s_txt = "no safety controller"
    ax.set_xlim(-half, half)
    ax.set_ylim(x0, x1)
    ax.set_aspect("equal")
    ax.set_xticks(np.arange(-10, half + 1e-9, 5))    # [m] the metre scale
    ax.set_yticks(np.arange(0, x1 + 1e-9, 5))
    ax.tick_params(labelsize=7)
    ax.set_xlabel("metres to the right", fontsize=8)
    ax.set_ylabel("metres ahead", fontsize=8)
    why = f"STOP: {record.stop_reason}" if record.stop_reason else "driving"
    if getattr(record, "forced_forward", False):
        why += ", PUSHED (deadlock timeout)"
    ax.set_title(f"t = {record.t_s:.1f} s: v = {record.speed_mps:.1f} m/s, v_d = {record.v_desired:.1f} m/s\n"
                 f"{s_txt}, {len(record.detections)} objects; {why}", fontsize=9)
    if legend:
        _mind_map_legend(ax)
    return ax


def _mind_map_legend(ax: plt.Axes) -> None:
    """The mind map's key, below the axes, on the map's own dark background."""
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    handles = [Patch(fc=EGO_RGB, label="ego"), Patch(fc=MIND_NOW_RGB, label="object now"),
               Patch(fc="none", ec=MIND_FORECAST_RGB, ls="--", label="forecast 0.5, 1, 2 s"),
               Line2D([], [], ls="", marker="o", ms=4, color=MIND_WAYPOINT_RGB, label="waypoints"),
               Line2D([], [], lw=3, color=MIND_SAFE_RGB, label="free path to s1'"),
               Line2D([], [], ls="", marker="_", ms=12, mew=2, color=MIND_SAFE_RGB, label="s2'")]
    ax.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, -0.1), ncol=3, fontsize=7,
              facecolor=MIND_BG_RGB, labelcolor="w", framealpha=1.0, handlelength=1.5, columnspacing=1.0)


def _mind_map_layout(fig: plt.Figure, record, views: dict | None) -> None:
    """Fill fig: camera views (left, front, right; focus below the front) beside the mind map."""
    # Fixed margins leave room for the key below the map (constrained layout would double the drawing time).
    if not views:
        draw_mind_map(record, fig.add_subplot(fig.add_gridspec(1, 1, left=0.14, right=0.96, bottom=0.24, top=0.88)[0]))
        return
    grid = fig.add_gridspec(2, 3, left=0.02, right=0.56, bottom=0.17, top=0.9, wspace=0.08)   # the cameras
    for name, cell in [("left", grid[0, 0]), ("front", grid[0, 1]), ("right", grid[0, 2]), ("focus", grid[1, 1])]:
        if views.get(name) is not None:
            a = fig.add_subplot(cell)
            a.imshow(np.asarray(views[name]).transpose(1, 2, 0))
            a.set_title(name, fontsize=9)
            a.axis("off")
    draw_mind_map(record, fig.add_subplot(fig.add_gridspec(1, 1, left=0.63, right=0.98, bottom=0.17, top=0.9)[0]))


def mind_map_figure(record, views: dict | None = None) -> plt.Figure:
    """The mind map beside the camera views when given ({"front", "left", "right", "focus"}:
    (3, H, W) uint8, as `preprocess.crop_views` returns them)."""
    fig = plt.figure(figsize=(10, 5.6) if views else (4.5, 5.6))
    _mind_map_layout(fig, record, views)
    return fig


def animate_mind_map(records: Sequence, path: str | Path, views: Sequence[dict | None] | None = None,
                     every: int = 10, fps: int = 10, dpi: int = 70) -> Path:
    """GIF of the mind map, one frame per `every` records (20 Hz records: every=10 shows one
    frame per 0.5 s). views: one dict of camera views per record (or None entries), or None."""
    idx = list(range(0, len(records), max(int(every), 1)))
    if not idx:
        raise ValueError("animate_mind_map needs at least one record (run the agent with keep_records=True)")
    path = Path(path)
    with_views = views is not None and any(v for v in views)
    fig = plt.figure(figsize=(10, 5.6) if with_views else (4.5, 5.6))

    def update(k: int):
        fig.clear()
        _mind_map_layout(fig, records[idx[k]], views[idx[k]] if with_views else None)
        return []

    return _save_gif(fig, update, len(idx), path, fps, dpi)


# ---------------------------------------------------------------------------------------------
# Decoder attention on the views (paper Fig. 3(b); owner: lesson 11)
# ---------------------------------------------------------------------------------------------
def view_attention(attention_qn: np.ndarray, token_layout: dict, view: str, queries) -> np.ndarray:
    """How much the given decoder queries attend to each feature cell of one view.

    attention_qn: (Q, N) cross-attention of one sample (one decoder layer, averaged over heads:
    `model(batch, return_attention=True)["attention"][layer][0]`). token_layout: the model's
    `token_layout()` ({view: {"start", "grid": (h, w), ...}}; a view's h * w cell tokens are
    row-major, its global token is left out). queries: indices into Q (e.g. density-map cells).
    Returns (h, w) float: the mean over the queries of their attention weight on each cell
    (not renormalised, so its sum is the share of attention the view receives).
    """
    att = np.asarray(attention_qn, dtype=np.float64)
    if att.ndim != 2:
        raise ValueError(f"attention_qn must be (Q, N) for one sample, got shape {att.shape}")
    lay = token_layout[view]
    h, w = lay["grid"]
    q = np.atleast_1d(np.asarray(queries, dtype=np.int64))
    cells = att[q, lay["start"]: lay["start"] + h * w]      # (len(q), h * w)
    return cells.mean(axis=0).reshape(h, w)


# ---------------------------------------------------------------------------------------------
# Where a drive's time goes (owner: time_budget.py)
# ---------------------------------------------------------------------------------------------
TIME_BUDGET_COLORS = {"driving": "#4caf50", "light: red": "#e53935", "light: misread": "#ff8a80",
                      "stop sign": "#8e24aa", "stop sign: misread": "#ce93d8", "object: real": "#1565c0",
                      "object: misplaced": "#42a5f5", "object: phantom": "#bbdefb", "held: no object": "#9e9e9e",
                      "pushed": "#212121"}


def plot_time_budget(report: dict, path: str | Path | None = None) -> plt.Figure:
    """One horizontal bar per (route, seed) of `time_budget.time_budget`'s report: the seconds of
    each category, stacked, in the categories' order; the route's end reason beside it."""
    runs = report["runs"]
    fig, ax = plt.subplots(figsize=(10, 0.45 * len(runs) + 1.6))
    labels = [f"{r['route']} s{r['seed']}" for r in runs]
    left = np.zeros(len(runs))
    for cat in runs[0]["seconds"] if runs else ():   # the report keeps time_budget.CATEGORIES' order
        width = np.array([r["seconds"][cat] for r in runs])
        ax.barh(labels, width, left=left, color=TIME_BUDGET_COLORS.get(cat, "#bdbdbd"), label=cat,
                edgecolor="white", linewidth=0.3)
        left += width
    for y, (r, x) in enumerate(zip(runs, left)):
        m = r["metrics"]
        ax.text(x + 2, y, f"{m.get('end_reason')}  DS {m['DS']:.0f} RC {m['RC']:.0f}", va="center", fontsize=7)
    ax.invert_yaxis()
    ax.set_xlabel("simulated time [s]")
    ax.set_xlim(0, (left.max() if runs else 0.0) * 1.35 + 1)
    ax.set_title(f"where the time goes: {report['agent']}, {report['town']}, {report['weather']}", fontsize=10)
    ax.legend(fontsize=7, ncol=5, loc="upper center", bbox_to_anchor=(0.5, -0.25 if len(runs) < 4 else -0.08))
    fig.subplots_adjust(left=0.14, right=0.98, top=0.9, bottom=0.3 if len(runs) < 4 else 0.14)
    if path is not None:
        save_figure(fig, path)
        plt.close(fig)
    return fig
