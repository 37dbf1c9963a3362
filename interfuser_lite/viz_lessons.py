"""The figures of the lessons' demonstrations and widgets (lessons 04, 07, 09, 10).

Each function draws one figure a lesson shows, from arrays the lesson computed, so that the
lesson's cell shows what is taught and not how it is plotted. They follow the rules the
course's figures keep: every label in full, legends beside the data (never over it), one
quantity per axis, and each line of a figure inside its axes. Part of `viz` (it stands beside
the import chain, docs/ARCHITECTURE.md): like viz it imports the rest of the package only
inside the functions that need it.
"""
from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np

from interfuser_lite.world.vehicle import EGO_LENGTH_M, EGO_WIDTH_M

# ipywidgets' style that shows a control's description in full (the default box is 80 px wide).
FULL_LABEL = {"description_width": "initial"}


# ---------------------------------------------------------------------------------------------
# Lesson 09: the LP's feasible region and the pedestrian scene
# ---------------------------------------------------------------------------------------------
def lp_region(ax: plt.Axes, v0: float, s1: float, s2: float, params, lp, t_s: float) -> None:
    """The paper-form LP of one step in the (v1, v2) plane [m/s]: the feasible set (blue), each
    constraint's line, and the optimum (star). v0 [m/s], s1, s2 [m] after the margin; params: a
    `safety_lp.LPParams`; lp: its `LPResult`; t_s: the step's time [s], for the title.

    The window holds every constraint line; a line that would need a window more than twice the
    largest reachable speed (it cannot bind) is shown as an arrow at the edge, its value in the legend.
    The legend goes below the axes.
    """
    T, (_, D), v_max = params.T, params.coefficients("paper"), params.v_max
    s1_edge = s1 / T - v0                 # first step within s1: v1 <= s1 / T - v0
    c2 = s2 / T - v0                      # two steps within s2: 2 v1 + v2 <= s2 / T - v0; meets v2 = v1 at c2 / 3
    cap = 2.0 * max(v_max, v0 + D)
    lo = min(0.0, v0 - D, s1_edge, c2 / 3) - 1.0
    hi = max(v_max, v0 + D, *(x for x in (s1_edge, c2 / 3) if x <= cap)) + 1.0
    g = np.linspace(lo, hi, 401)
    V1, V2 = np.meshgrid(g, g)
    ok = ((v0 + V1) * T <= s1) & ((v0 + 2 * V1 + V2) * T <= s2) & (np.abs(V1 - v0) <= D) \
        & (np.abs(V2 - V1) <= D) & (V1 >= 0) & (V2 >= 0) & (V1 <= v_max) & (V2 <= v_max)
    if ok.any():
        ax.contourf(V1, V2, ok, levels=[0.5, 1.5], colors=["tab:blue"], alpha=0.45)
        ax.fill([], [], color="tab:blue", alpha=0.45, label="feasible (v1, v2)")
    mid = 0.5 * (lo + hi)
    if c2 / 3 <= hi:
        ax.plot(g, c2 - 2 * g, "tab:red", lw=1.2, label="two steps within s2")
    else:
        ax.annotate("", (hi - 0.2, hi - 0.2), (hi - 1.2, hi - 1.2), arrowprops={"arrowstyle": "->", "color": "tab:red"})
        ax.plot([], [], "tab:red", label=f"two steps within s2: 2 v1 + v2 <= {c2:.1f} (beyond the plot)")
    if s1_edge <= hi:
        ax.axvline(s1_edge, color="tab:orange", lw=1.2, label="first step within s1")
    else:
        ax.plot([hi - 0.3], [mid], ">", color="tab:orange", ms=9,
                label=f"first step within s1: v1 <= {s1_edge:.1f} (beyond the plot)")
    for k, edge in enumerate((v0 - D, v0 + D)):
        ax.axvline(edge, color="tab:green", lw=1, ls="--", label="|v1 - v0| <= D" if k == 0 else None)
    for k, sign in enumerate((1, -1)):
        ax.plot(g, g + sign * D, "tab:purple", lw=1, ls="--", label="|v2 - v1| <= D" if k == 0 else None)
    ax.axhline(v_max, color="0.4", ls=":", lw=1.2, label="v_max")
    ax.axvline(v_max, color="0.4", ls=":", lw=1.2)
    ax.axhline(0, color="k", lw=0.6)
    ax.axvline(0, color="k", lw=0.6)
    if lp.feasible:
        ax.plot(lp.v1, lp.v2, "k*", ms=14, label=f"optimum v1 = {lp.v1:.2f}")
    ax.set(xlim=(lo, hi), ylim=(lo, hi), aspect="equal", xlabel="v1 [m/s]", ylabel="v2 [m/s]")
    ax.set_title(f"LP at t = {t_s:.1f} s: v0 = {v0:.2f} m/s, s1 = {s1:.1f} m, s2 = {s2:.1f} m\n"
                 + (f"optimum v1 = {lp.v1:.2f} m/s" if lp.feasible else "INFEASIBLE: brake"), fontsize=10)
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.13), ncol=2, fontsize=8, frameon=False)


def speed_and_gap(ax_speed: plt.Axes, ax_gap: plt.Axes, t: np.ndarray, speed: np.ndarray, v_desired: np.ndarray,
                  feasible: np.ndarray, gap: np.ndarray, t_mark: float, title: str) -> None:
    """A drive's speed (m/s, top) and a gap (m, below) on their own axes, sharing the time axis.

    t, speed, v_desired, feasible, gap: (K,) per control step [s, m/s, m/s, bool, m; NaN where there
    is no gap to show]. t_mark: a dotted line at that time [s] on both. Legends right of the axes.
    """
    ax_speed.plot(t, speed, lw=2, label="speed")
    ax_speed.plot(t, v_desired, "k--", lw=1, label="desired speed v_d")
    ax_speed.fill_between(t, 0, 1, where=np.asarray(feasible) < 0.5, transform=ax_speed.get_xaxis_transform(),
                          color="tab:red", alpha=0.15, step="post", label="LP infeasible")
    top = max(float(np.nanmax(speed)), float(np.nanmax(v_desired)), 1.0)
    ax_speed.set(ylabel="speed [m/s]", ylim=(0, 1.15 * top))
    ax_speed.set_title(title, fontsize=10)
    ax_gap.plot(t, gap, color="tab:gray", lw=2, label="car front to pedestrian,\nwhile it is in the lane")
    if not np.isfinite(gap).any():
        ax_gap.text(0.5, 0.5, "the pedestrian never stood in the car's way", transform=ax_gap.transAxes,
                    ha="center", va="center", fontsize=9)
    ax_gap.set(xlabel="t [s]", ylabel="gap [m]", ylim=(0, max(float(np.nanmax(gap, initial=0.0)), 1.0) * 1.15))
    for ax in (ax_speed, ax_gap):
        ax.axvline(t_mark, color="k", lw=0.8, ls=":", label="the LP step on the left")
        ax.set_xlim(t[0], t[-1])
        ax.legend(loc="center left", bbox_to_anchor=(1.01, 0.5), fontsize=8)


def sweep_figure(waypoints: np.ndarray, forecasts: list, s_primes: tuple, title: str,
                 ego_size: tuple = (EGO_LENGTH_M, EGO_WIDTH_M)) -> plt.Figure:
    """The safe-distance sweep of lesson 09, ego frame, forward up: the ego footprint (gold) and a few of
    its positions along the path (grey), the objects forecast at 0.5 s and 1 s (orange, red; forecasts:
    two (N, 5) box arrays [x, y, yaw, length, width]), the last free footprint of each (s_primes: s1', s2'
    [m] of arc length, light), the waypoints (L, 2) [m]. The legend goes right of the axes."""
    from interfuser_lite.driving.safe_distance import sample_path

    arc, xy, yaw = sample_path(waypoints)
    fig, ax = plt.subplots(figsize=(6.5, 6))
    for i in range(0, len(arc), 16):
        draw_boxes(ax, [*xy[i], yaw[i], *ego_size], "0.6", lw=0.6, label="ego along the path" if i == 0 else None)
    colours = ("tab:orange", "tab:red")
    for k, (s, colour) in enumerate(zip(s_primes, colours)):
        i = min(int(np.searchsorted(arc, s)), len(arc) - 1)
        _fill_box(ax, [*xy[i], yaw[i], *ego_size], fc=colour, alpha=0.25, ec=colour,
                  label=f"last free footprint: s{k + 1}'")
    _fill_box(ax, [0, 0, 0, *ego_size], fc="gold", ec="k", label="ego now")
    for boxes, colour, h in zip(forecasts, colours, (0.5, 1.0)):
        for j, box in enumerate(np.asarray(boxes).reshape(-1, 5)):
            _fill_box(ax, box, fc=colour, ec="k", label=f"object at t = {h} s" if j == 0 else None)
    ax.plot(-np.r_[0, waypoints[:, 1]], np.r_[0, waypoints[:, 0]], "o-", color="tab:blue", ms=4, label="waypoints")
    ax.set(xlim=(-8, 8), ylim=(-4, 22), aspect="equal", xlabel="metres to the right (-y)",
           ylabel="metres ahead (x)", title=title)
    ax.legend(loc="center left", bbox_to_anchor=(1.02, 0.5), fontsize=8)
    return fig


def _fill_box(ax: plt.Axes, box, **kw) -> None:
    """One filled ego-frame box [x, y, yaw, length, width] in the BEV plot layout."""
    from interfuser_lite.viz import ego_to_plot
    from interfuser_lite.world.geometry import box_corners

    ax.fill(*ego_to_plot(box_corners(*box)).T, **kw)


def pid_figure(t: np.ndarray, speed: np.ndarray, v_plan: np.ndarray, throttle: np.ndarray, brake: np.ndarray,
               x: np.ndarray, y: np.ndarray, lane_y: np.ndarray, steer: np.ndarray) -> plt.Figure:
    """Lesson 09's PID drive, one quantity per axis: left, speed and plan [m/s] over t [s], and below the
    throttle and brake commands [0, 1]; right, the car's and the lane's y [m] over x [m], and below the
    steering command [-1, 1]. All arrays (K,) per control step."""
    fig, axes = plt.subplots(2, 2, figsize=(12, 5.6), sharex="col", gridspec_kw={"height_ratios": [1.6, 1]})
    axes[0, 0].plot(t, v_plan, "k--", label="v_d (plan)")
    axes[0, 0].plot(t, speed, label="speed")
    axes[0, 0].set(ylabel="speed [m/s]", title="speed PID")
    axes[1, 0].plot(t, throttle, color="tab:green", label="throttle")
    axes[1, 0].plot(t, brake, color="tab:red", label="brake")
    axes[1, 0].set(xlabel="t [s]", ylabel="command", ylim=(-0.05, 1.05))
    axes[0, 1].plot(x, lane_y, "k--", label="lane centre")
    axes[0, 1].plot(x, y, label="car")
    axes[0, 1].set(ylabel="y [m]", title="heading PID: a lane change to the left")
    axes[1, 1].plot(x, steer, color="tab:purple", label="steer command")
    axes[1, 1].axhline(0, color="k", lw=0.5)
    axes[1, 1].set(xlabel="x [m]", ylabel="steer")
    for ax in axes.flat:
        ax.legend(loc="center left", bbox_to_anchor=(1.01, 0.5), fontsize=8)
    fig.subplots_adjust(left=0.06, right=0.86, wspace=0.55, hspace=0.12)
    return fig


def stop_sign_figure(t: np.ndarray, speed: np.ndarray, to_line: np.ndarray, sign_on: np.ndarray,
                     states: list) -> plt.Figure:
    """Lesson 09's stop-sign drive, one quantity per axis: the speed [m/s] (top) and the distance from
    the car's front to the stop line [m] (below) over t [s], with the time the stop-sign output is on
    (red band, sign_on (K,) bool) and the rule's state per step (`states`, K names) as coloured bands."""
    fig, (ax_v, ax_d) = plt.subplots(2, 1, figsize=(10, 5), sharex=True)
    ax_v.plot(t, speed, label="speed")
    ax_v.set(ylabel="speed [m/s]", ylim=(0, None), title="stop sign: brake to the line, stand 1 s, go")
    ax_d.plot(t, to_line, color="tab:brown", label="car front to stop line")
    ax_d.axhline(0, color="k", lw=0.5)
    ax_d.set(xlabel="t [s]", ylabel="distance [m]", xlim=(t[0], t[-1]))
    for ax in (ax_v, ax_d):
        ax.fill_between(t, 0, 1, where=np.asarray(sign_on) > 0.5, transform=ax.get_xaxis_transform(),
                        color="tab:red", alpha=0.12, label="stop-sign output on")
    for name, colour in (("stopping", "tab:orange"), ("released", "tab:green")):
        on = np.array([s == name for s in states])
        ax_d.fill_between(t, 0, 0.08, where=on, transform=ax_d.get_xaxis_transform(), color=colour,
                          label=f"rule state: {name}")
    for ax in (ax_v, ax_d):
        ax.legend(loc="center left", bbox_to_anchor=(1.01, 0.5), fontsize=8)
    fig.subplots_adjust(right=0.78, hspace=0.12)
    return fig


def controller_figure(block: tuple, params, log: dict, title: str) -> plt.Figure:
    """Lesson 09's widget: the LP at the step `block` = (t_s, v0, s1, s2, lp) on the left (`lp_region`),
    the drive's speed and gap on the right (`speed_and_gap`; log: its keyword arrays t, speed, v_desired,
    feasible, gap)."""
    # Fixed margins, not constrained layout (which doubles the redraw): the legends outside the axes are
    # kept by the inline backend's tight bounding box.
    fig = plt.figure(figsize=(13, 5.2))
    grid = fig.add_gridspec(2, 2, width_ratios=[1, 1.45], left=0.05, right=0.84, bottom=0.08, top=0.9,
                            wspace=0.18, hspace=0.3)
    t_s, v0, s1, s2, lp = block
    lp_region(fig.add_subplot(grid[:, 0]), v0, s1, s2, params, lp, t_s)
    ax_speed = fig.add_subplot(grid[0, 1])
    speed_and_gap(ax_speed, fig.add_subplot(grid[1, 1], sharex=ax_speed), t_mark=t_s, title=title, **log)
    return fig


# ---------------------------------------------------------------------------------------------
# Lesson 04: where the encoder's tokens and the decoder's queries look
# ---------------------------------------------------------------------------------------------
def encoder_attention_figure(first_layer: np.ndarray, shares: list, layout: dict, title: str) -> plt.Figure:
    """The encoder's self-attention of one sample: first_layer (N, N) weights of layer 1 (square root,
    view boundaries in cyan), then per layer the (V, V) share of each view's attention that goes to each
    view (`shares`, rows sum to 1). layout: the model's `token_layout()`."""
    views = list(layout)
    fig, axes = plt.subplots(1, 1 + len(shares), figsize=(5 + 3.6 * len(shares), 4.2), constrained_layout=True)
    axes[0].imshow(np.asarray(first_layer) ** 0.5, cmap="magma")      # sqrt: the small weights become visible
    for s in layout.values():
        axes[0].axhline(s["stop"] - 0.5, color="c", lw=0.7)
        axes[0].axvline(s["stop"] - 0.5, color="c", lw=0.7)
    mids = [(s["start"] + s["stop"]) / 2 for s in layout.values()]
    axes[0].set(xticks=mids, xticklabels=views, yticks=mids, yticklabels=views, xlabel="key token",
                ylabel="query token", title=f"{title}: layer 1 (sqrt of the weight)")
    for k, (ax, m) in enumerate(zip(axes[1:], shares)):
        m = np.asarray(m)
        ax.imshow(m, cmap="viridis", vmin=0, vmax=1)
        for i in range(len(views)):
            for j in range(len(views)):
                ax.text(j, i, f"{m[i, j]:.0%}", ha="center", va="center", color="w" if m[i, j] < 0.6 else "k",
                        fontsize=8)
        ax.set(xticks=range(len(views)), xticklabels=views, yticks=range(len(views)), yticklabels=views,
               title=f"layer {k + 1}: attention share per view")
    return fig


def _view_picture(batch: dict, view: str) -> np.ndarray:
    """(H, W, 3) in [0, 1] of one view of a batch of one: the camera image, or the LiDAR BEV (red: above
    the split, green: below)."""
    from interfuser_lite import preprocess

    if view == "lidar":
        bev = np.asarray(batch["lidar"][0])
        return np.clip(np.stack([bev[1], bev[0], np.zeros_like(bev[0])], -1), 0, 1)
    return preprocess.denormalize_image(batch[view][0]).transpose(1, 2, 0)


def attention_viewer_figure(weights: np.ndarray, layout: dict, batch: dict, density_prob: np.ndarray,
                            waypoints: np.ndarray, actors: np.ndarray, title: str, cell: tuple | None = None,
                            waypoint: int | None = None,
                            views: tuple = ("left", "front", "right", "focus", "lidar")) -> plt.Figure:
    """One decoder query's cross-attention on the views, and the query on the density map.

    weights: (N,) the query's weights over the N tokens (they sum to 1). Each view's overlay is on its own
    scale - brightest and most opaque at that view's highest cell - because one view (the LiDAR) takes most
    of the weight and would leave the others blank on a shared scale; each title gives the view's share
    of the total, its global token's, and its highest cell's weight, which compare across views.
    batch: the model's batch of one (the pictures); density_prob: (R, R) predicted probability; waypoints:
    (L, 2) [m] ego frame; actors: the frame's true actors (data.ACTOR_DTYPE). cell = (row, col) or
    waypoint = k marks the query in the last panel.
    """
    from interfuser_lite.course.samples import draw_actor_boxes

    w = np.asarray(weights, dtype=np.float64)
    fig, axes = plt.subplots(2, 3, figsize=(13, 8.4), constrained_layout=True)
    for ax, view in zip(axes.flat, views):
        s = layout[view]
        picture = _view_picture(batch, view)
        ax.imshow(picture)
        cells = w[s["start"]:s["global"]].reshape(s["grid"])
        heat = cells / max(float(cells.max()), 1e-12)                     # (h, w) in [0, 1], this view's scale
        overlay = plt.cm.inferno(heat)                                    # (h, w, 4) RGBA
        overlay[..., 3] = 0.85 * heat                                     # opaque where the query looks
        height, width = picture.shape[:2]
        ax.imshow(overlay, extent=(-0.5, width - 0.5, height - 0.5, -0.5), interpolation="nearest")
        ax.set(xticks=[], yticks=[])
        ax.set_title(f"{view}: {w[s['start']:s['stop']].sum():.0%} of the weight (global {w[s['global']]:.0%})\n"
                     f"brightest cell {cells.max():.1%}", fontsize=10)
    ax = axes.flat[5]
    ax.imshow(density_prob, cmap="gray", vmin=0, vmax=1, extent=(-10, 10, -2, 18))
    draw_actor_boxes(ax, actors, ahead_m=18.0, half_width_m=10.0, behind_m=2.0, label=False)
    ax.plot(-waypoints[:, 1], waypoints[:, 0], "o", color="#4488ff", ms=4)
    ax.plot(0, 0, "s", color="gold", ms=8)
    if cell is not None:
        row, col = cell
        ax.add_patch(plt.Rectangle((col - 10, 17 - row), 1, 1, fill=False, color="red", lw=2))
    if waypoint is not None:
        ax.plot(-waypoints[waypoint, 1], waypoints[waypoint, 0], "o", color="red", ms=10, mfc="none", mew=2)
    ax.set(title=title, xlabel="metres to the right", ylabel="metres ahead")
    fig.suptitle("each view on its own colour scale: brightest = that view's highest cell (its weight in the title)",
                 fontsize=10)
    return fig


# ---------------------------------------------------------------------------------------------
# Lesson 07: the density map, its decoded boxes, and the thresholds' trade-off
# ---------------------------------------------------------------------------------------------
DENSITY_EXTENT = (-10, 10, -2, 18)   # [m] the 20 x 20 density grid in the BEV plot layout: right, ahead


def prob_map(ax: plt.Axes, prob: np.ndarray, title: str, vmax: float = 1.0):
    """The (20, 20) probability channel on the density grid (metres to the right, metres ahead), the ego
    as a yellow triangle at the origin. Returns the image (for a colour bar)."""
    im = ax.imshow(prob, extent=DENSITY_EXTENT, cmap="magma", vmin=0, vmax=vmax)
    ax.plot([0], [0], "y^", ms=10)
    ax.set(title=title, xlabel="metres to the right", ylabel="metres ahead")
    return im


def draw_boxes(ax: plt.Axes, boxes: np.ndarray, colour: str = "w", lw: float = 1.5, ls: str = "-",
               label: str | None = None) -> None:
    """(N, 5) ego-frame boxes [x, y, heading, length, width] [m, rad] in the BEV plot layout."""
    from matplotlib.patches import Polygon

    from interfuser_lite.viz import ego_to_plot
    from interfuser_lite.world.geometry import box_corners

    for k, box in enumerate(np.asarray(boxes, dtype=np.float64).reshape(-1, 5)):
        ax.add_patch(Polygon(ego_to_plot(box_corners(*box)), closed=True, fill=False, edgecolor=colour, lw=lw, ls=ls,
                             label=label if k == 0 else None))


def decoded_frame(ax: plt.Axes, prob: np.ndarray, boxes: np.ndarray, matched: np.ndarray, truth_xy: np.ndarray,
                  actors: np.ndarray, title: str) -> None:
    """One frame's decoding: its probability map, the true footprints (actors: data.ACTOR_DTYPE records),
    the decoded boxes (N, 5) - white when `matched` (N,) bool says a true object is near, red dashed
    (a phantom) otherwise - and the true centres (M, 2) [m] ego frame. The legend goes below the axes."""
    from interfuser_lite.course.samples import draw_actor_boxes

    matched = np.asarray(matched, dtype=bool)
    prob_map(ax, prob, title)
    draw_actor_boxes(ax, actors, ahead_m=18, half_width_m=10, behind_m=2, label=False)
    draw_boxes(ax, boxes[matched], "w", label="detection")
    draw_boxes(ax, boxes[~matched], "r", ls="--", label="phantom (nothing within 1.5 m)")
    if len(truth_xy):
        ax.plot(-truth_xy[:, 1], truth_xy[:, 0], "x", color="lime", ms=8, label="true centre")
    ax.set(xlim=DENSITY_EXTENT[:2], ylim=DENSITY_EXTENT[2:])
    if ax.get_legend_handles_labels()[0]:   # dark, as the map: the white detection boxes must show
        ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.12), ncol=3, fontsize=8, facecolor="0.15",
                  labelcolor="w", framealpha=1.0)


def probability_histogram(ax: plt.Axes, prob_empty: np.ndarray, prob_object: np.ndarray,
                          thresholds: dict[str, float]) -> None:
    """Histograms (log density) of predicted probabilities at empty cells and at cells holding an object,
    with a dashed line and its name at each of `thresholds` ({name: value})."""
    bins = np.linspace(0, 1, 41)
    ax.hist(prob_empty, bins=bins, alpha=0.6, density=True, label="empty cells")
    ax.hist(prob_object, bins=bins, alpha=0.6, density=True, label="cells with an object")
    ax.set(yscale="log", xlabel="predicted probability", ylabel="density (log)")
    for name, t in thresholds.items():
        ax.axvline(t, color="k", ls="--", lw=1)
        ax.text(t, 0.97, f" {name}", fontsize=8, va="top", transform=ax.get_xaxis_transform())
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.15), ncol=2, fontsize=8, frameon=False)


def criteria_notes(threshold1: float, threshold2: float, threshold2_asked: float | None = None) -> list[str]:
    """Sentences for the settings at which a criterion of the decoding rule does nothing (empty when both
    work): threshold1 >= 1 (no probability exceeds it), threshold2 >= 1, threshold2 >= threshold1
    (criterion 2 finds only cells that criterion 1 already has), and a threshold2 the widget lowered
    to threshold1 (threshold2_asked: the slider's value)."""
    notes = []
    if threshold2_asked is not None and threshold2_asked > threshold2:
        notes.append(f"threshold2 {threshold2_asked:.2f} is above threshold1: the rule needs threshold2 <= "
                     f"threshold1, so {threshold2:.2f} is used")
    if threshold1 >= 1.0:
        notes.append(f"threshold1 = {threshold1:.2f} switches criterion 1 off: no probability is above 1, "
                     "so only local maxima above threshold2 count")
    if threshold2 >= 1.0:
        notes.append(f"threshold2 = {threshold2:.2f} switches criterion 2 off: no probability is above 1")
    elif threshold2 >= threshold1:
        notes.append("threshold2 = threshold1: criterion 2 adds nothing that criterion 1 does not already find")
    return notes


def _label_points(ax: plt.Axes, xy: np.ndarray, texts: list[str], size_pt: tuple = (22.0, 9.0)) -> None:
    """Write texts[k] beside point xy[k] (data coordinates) where it overlaps no label written before: the
    first free one of a few offsets around the point, with a thin leader line when it is not the nearest;
    a point with no free place stays unlabelled (its neighbours' labels tell its value)."""
    offsets = [(4, 3), (4, -11), (-26, 3), (-26, -11), (4, 15), (-26, 15), (4, -23), (-26, -23), (30, 3), (-52, 3)]
    to_pt = 72.0 / ax.figure.dpi
    placed: list[tuple[float, float]] = []
    for (x, y), text in zip(np.asarray(xy, dtype=np.float64), texts):
        px, py = ax.transData.transform((x, y)) * to_pt          # [pt] the point on the page
        for k, (dx, dy) in enumerate(offsets):
            box = (px + dx, py + dy)
            if all(abs(box[0] - bx) > size_pt[0] or abs(box[1] - by) > size_pt[1] for bx, by in placed):
                placed.append(box)
                ax.annotate(text, (x, y), textcoords="offset points", xytext=(dx, dy), fontsize=7, color="0.2",
                            arrowprops={"arrowstyle": "-", "color": "0.6", "lw": 0.5} if k else None)
                break


def pr_curve(ax: plt.Axes, sweep: np.ndarray, threshold1: float, paper: tuple, yours: tuple) -> None:
    """Precision against recall: `sweep` (K, 3) rows (threshold2, precision, recall) at this threshold1,
    each point labelled with its threshold2 (where labels would collide, every few); `paper` and `yours`
    (precision, recall) marked. The legend goes below the axes."""
    sweep = np.asarray(sweep, dtype=np.float64).reshape(-1, 3)
    ax.plot(sweep[:, 2], sweep[:, 1], ".-", color="0.5", label=f"sweep threshold2 (threshold1 {threshold1:.2f})")
    ax.plot([paper[1]], [paper[0]], "ks", ms=9, label="paper: 0.9 / 0.5")
    ax.plot([yours[1]], [yours[0]], "r*", ms=14, label="your thresholds")
    # The window of the points (not 0..1), so that the threshold2 labels of a cluster have room.
    p_all, r_all = np.r_[sweep[:, 1], paper[0], yours[0]], np.r_[sweep[:, 2], paper[1], yours[1]]
    ax.set(xlim=(max(r_all.min() - 0.1, 0.0), min(r_all.max() + 0.1, 1.05)),
           ylim=(max(p_all.min() - 0.1, 0.0), min(p_all.max() + 0.1, 1.05)), xlabel="recall", ylabel="precision",
           title="precision-recall over the sample\n(each point labelled with its threshold2)")
    _label_points(ax, sweep[:, [2, 1]], [f"{t2:.2f}" for t2 in sweep[:, 0]])
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.13), ncol=2, fontsize=8, frameon=False)


# ---------------------------------------------------------------------------------------------
# Lesson 10: a drive at a glance, and the speed rules side by side
# ---------------------------------------------------------------------------------------------
def drive_overview(scenes: list, records: list, adversarial_events: list, title: str) -> plt.Figure:
    """Three top-down snapshots of a drive (first, middle, last of `scenes`: world.scene.Scene) and its
    speed and desired speed [m/s] from the controller's `records` (safety_controller.StepRecord), red where a rule
    stopped the car, a purple line at each adversarial event's trigger (`adversarial_events`: the world's
    metrics entries, with "t_trigger_s"). The speed plot's legend sits below it."""
    from interfuser_lite.viz import draw_topdown

    fig, axes = plt.subplots(1, 4, figsize=(16, 4.8), layout="constrained")
    for ax, k in zip(axes[:3], np.linspace(0, len(scenes) - 1, 3).astype(int)):
        draw_topdown(scenes[k], ax, view_m=40.0, title=f"t = {scenes[k].t_s:.1f} s")
    ax = axes[3]
    t = np.array([r.t_s for r in records])
    ax.plot(t, [r.speed_mps for r in records], label="speed")
    ax.plot(t, [r.v_desired for r in records], "k--", lw=0.8, label="desired speed v_d")
    stop = np.array([r.stop_reason is not None for r in records])
    ax.fill_between(t, 0, 1, where=stop, transform=ax.get_xaxis_transform(), color="tab:red", alpha=0.15,
                    label="stopped by a rule (light, sign, LP)")
    shown = [a["t_trigger_s"] for a in adversarial_events
             if a.get("t_trigger_s") is not None and a["t_trigger_s"] <= t[-1]]
    for k, t_event in enumerate(shown):
        ax.axvline(t_event, color="tab:purple", lw=0.8, label="adversarial event" if k == 0 else None)
    ax.set(xlabel="t [s]", ylabel="speed [m/s]", xlim=(t[0], t[-1]), title=title)
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.17), ncol=2, fontsize=9, frameon=False)
    return fig


def metric_bars(reports: list, keys: list, title: str) -> plt.Figure:
    """Grouped bars, one group per metric and one bar per report (mean, with the std over seeds as error
    bars): reports as `evaluate` writes them ({"label", "aggregate": {"mean", "std"}}); keys: (name in the
    aggregate, axis label, scale factor). The legend goes right of the axes."""
    fig, ax = plt.subplots(figsize=(10, 3.8), layout="constrained")
    width = 0.8 / len(reports)
    for j, rep in enumerate(reports):
        mean, std = rep["aggregate"]["mean"], rep["aggregate"]["std"]
        x = np.arange(len(keys)) + (j - (len(reports) - 1) / 2) * width
        ax.bar(x, [mean[k] * f for k, _, f in keys], width, yerr=[std[k] * f for k, _, f in keys], capsize=3,
               label=rep["label"])
    ax.set_xticks(np.arange(len(keys)), [label for _, label, _ in keys])
    ax.set_title(title)
    ax.legend(loc="center left", bbox_to_anchor=(1.01, 0.5), fontsize=9)
    return fig
