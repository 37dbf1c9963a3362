"""The lessons' figures read at a glance (interfuser_lite/viz_lessons.py, viz.draw_mind_map): every
constraint line inside its axes, legends beside the data and not over it, one quantity per axis, the
threshold2 values on the precision-recall curve, a note for each criterion a threshold switches off,
and a key and a metre scale on the mind map."""
from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from interfuser_lite import viz, viz_lessons  # noqa: E402
from interfuser_lite.driving.safety_lp import LPParams, desired_speed  # noqa: E402


def _bbox(artist, fig):
    return artist.get_window_extent(fig.canvas.get_renderer())


def _legend_clear_of_axes(ax, fig) -> bool:
    """The legend's box and the axes' box do not overlap (the legend covers no data)."""
    legend, box = _bbox(ax.get_legend(), fig), _bbox(ax, fig)
    return legend.x0 >= box.x1 or legend.x1 <= box.x0 or legend.y0 >= box.y1 or legend.y1 <= box.y0


@pytest.mark.parametrize("v0, s1, s2", [(6.0, 18.0, 8.75), (6.0, 0.0, 0.0), (2.0, 40.0, 40.0), (8.0, 3.0, 30.0),
                                        (0.0, 1.0, 1.5), (12.0, 12.0, 12.0)])
def test_every_lp_constraint_line_is_inside_the_axes_or_named_beyond_it(v0, s1, s2):
    params = LPParams()
    fig, ax = plt.subplots()
    viz_lessons.lp_region(ax, v0, s1, s2, params, desired_speed(v0, s1, s2, params), 1.0)
    (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
    for line in ax.get_lines():
        x, y = np.asarray(line.get_xdata(), float), np.asarray(line.get_ydata(), float)
        if not len(x):                                   # a legend proxy, drawn nowhere
            continue
        where = f"{line.get_label()!r} outside the axes ({x0:.1f}..{x1:.1f}, {y0:.1f}..{y1:.1f})"
        if np.ptp(x) == 0 and np.allclose(y, [0, 1]):     # axvline: y in axes units
            assert x0 <= x[0] <= x1, where
        elif np.ptp(y) == 0 and np.allclose(x, [0, 1]):   # axhline
            assert y0 <= y[0] <= y1, where
        else:
            assert ((x >= x0) & (x <= x1) & (y >= y0) & (y <= y1)).any(), where
    texts = [t.get_text() for t in ax.get_legend().get_texts()]
    assert any("s2" in t for t in texts) and any("s1" in t for t in texts), texts
    fig.canvas.draw()
    assert _legend_clear_of_axes(ax, fig), "the LP's legend covers its region"
    plt.close(fig)


def test_controller_figure_puts_speed_and_gap_on_their_own_axes_with_legends_outside():
    params = LPParams()
    t = np.arange(0, 7, 0.05)
    log = dict(t=t, speed=np.full_like(t, 6.0), v_desired=np.full_like(t, 5.0), feasible=t > 1.0,
               gap=np.where(t < 3, 20 - 6 * t, np.nan))
    fig = viz_lessons.controller_figure((1.0, 6.0, 10.0, 12.0, desired_speed(6.0, 10.0, 12.0, params)), params, log,
                                        "f = 1.0")
    fig.canvas.draw()
    lp, speed, gap = fig.axes
    assert speed.get_ylabel() == "speed [m/s]" and gap.get_ylabel() == "gap [m]"
    for ax in fig.axes:
        assert _legend_clear_of_axes(ax, fig), f"the legend of {ax.get_ylabel()!r} covers its data"
    plt.close(fig)


def test_criteria_notes_name_each_criterion_a_threshold_switches_off():
    assert viz_lessons.criteria_notes(0.9, 0.5) == []
    off1 = viz_lessons.criteria_notes(1.0, 0.5)
    assert len(off1) == 1 and "switches criterion 1 off" in off1[0]
    assert any("criterion 2 off" in n for n in viz_lessons.criteria_notes(1.0, 1.0))
    capped = viz_lessons.criteria_notes(0.6, 0.6, threshold2_asked=0.8)
    assert "0.80 is above threshold1" in capped[0] and "0.60 is used" in capped[0]
    assert any("criterion 2 adds nothing" in n for n in capped)


def test_pr_curve_labels_points_with_threshold2_without_overlap():
    t2 = np.round(np.arange(0.05, 0.95, 0.05), 2)
    sweep = np.column_stack([t2, 0.5 + 0.4 * t2, 0.9 - 0.8 * t2 ** 3])    # a cluster at low threshold2
    fig, ax = plt.subplots(figsize=(5.5, 4.8), dpi=80)
    viz_lessons.pr_curve(ax, sweep, 0.9, (0.6, 0.8), (0.7, 0.5))
    fig.canvas.draw()
    labels = [a for a in ax.texts if a.get_text() in {f"{v:.2f}" for v in t2}]
    assert len(labels) >= len(t2) // 2, f"only {len(labels)} of {len(t2)} points labelled"
    boxes = [_bbox(a, fig) for a in labels]
    for i, a in enumerate(boxes):
        for b in boxes[i + 1:]:
            assert not a.overlaps(b), "two threshold2 labels overlap"
    assert _legend_clear_of_axes(ax, fig)
    plt.close(fig)


def test_mind_map_has_a_key_a_metre_scale_and_a_readable_title():
    from interfuser_lite.driving.decode import decode_density
    from interfuser_lite.driving.safety_controller import StepRecord

    waypoints = np.stack([2.0 * np.arange(1, 11), np.zeros(10)], axis=1)
    record = StepRecord(3.5, decode_density(np.zeros((20, 20, 7))), None, waypoints, (12.0, 8.0), (10.0, 6.0),
                        None, 6.5, 4.0, None, 3.2, v_desired=4.0)
    fig = viz.mind_map_figure(record)
    ax = fig.axes[0]
    texts = [t.get_text() for t in ax.get_legend().get_texts()]
    assert {"ego", "object now", "waypoints"} <= set(texts), texts
    assert len(ax.get_xticks()) >= 3 and "metres" in ax.get_xlabel() and "metres" in ax.get_ylabel()
    assert ax.title.get_fontsize() >= 9 and "t = 3.5 s" in ax.get_title()
    fig.canvas.draw()
    assert _legend_clear_of_axes(ax, fig), "the mind map's key covers the map"
    plt.close(fig)
