"""Colour mapping and legends of the viewer, and the gripper glyph geometry."""

from dataclasses import astuple

import numpy as np
import pytest

from client import Grasp
from pipeline.grippers import GRIPPERS
from web.colormap import NEUTRAL, colorbar_html, overlay_colors, overlay_legend_html, task_color, viridis
from web.glyphs import SEGMENTS, HandShape, grasps_segments, gripper_segments, score_colors


def test_viridis_ends_clipping_and_nan() -> None:
    rgb = viridis(np.array([0.0, 1.0, -3.0, 7.0, np.nan]))
    assert rgb.dtype == np.uint8 and rgb.shape == (5, 3)
    assert rgb[0].tolist() == [68, 1, 84] and rgb[1].tolist() == [253, 231, 37]
    assert rgb[2].tolist() == rgb[0].tolist() and rgb[3].tolist() == rgb[1].tolist()
    assert rgb[4].tolist() == NEUTRAL.astype(int).tolist()


def test_viridis_is_perceptually_ordered_and_rescales() -> None:
    x = np.linspace(0.0, 1.0, 101)
    rgb = viridis(x).astype(float)
    luminance = rgb @ np.array([0.2126, 0.7152, 0.0722])
    assert np.all(np.diff(luminance) > 0)  # brighter = higher value, also in greyscale
    # A variance range maps onto the same bar.
    assert np.array_equal(viridis(x * 3e-4 + 1e-5, 1e-5, 3.1e-4), viridis(x))
    assert np.array_equal(viridis(np.array([5.0]), 5.0, 5.0), viridis(np.array([0.0])))  # empty range


def test_overlay_strongest_task_wins() -> None:
    pour = np.array([0.0, 1.0, 0.2, 0.5])
    open_ = np.array([0.0, 0.0, 0.9, 0.5])
    rgb = overlay_colors({"pour": pour, "open": open_})
    assert rgb[0].tolist() == NEUTRAL.astype(int).tolist()  # no task here: grey
    assert rgb[1].tolist() == list(task_color(0))  # pour = 1: pure pour colour
    expected = np.round(0.1 * NEUTRAL + 0.9 * np.array(task_color(1))).astype(int)
    assert rgb[2].tolist() == expected.tolist()  # open is stronger at vertex 2
    with pytest.raises(ValueError):
        overlay_colors({})


def test_legends_name_the_range_and_tasks() -> None:
    bar = colorbar_html("variance <v>", 0.0, 2e-4, n_ticks=3, fmt="{:.2g}")
    assert "variance &lt;v&gt;" in bar and "linear-gradient" in bar
    assert all(t in bar for t in ("<span>0</span>", "<span>0.0001</span>", "<span>0.0002</span>"))
    legend = overlay_legend_html(["pour", "open"])
    assert "pour" in legend and "open" in legend and "#{:02x}{:02x}{:02x}".format(*task_color(1)) in legend


def _grasp(rank: int, score: float, position, approach, closing, width: float) -> Grasp:
    x, y = np.asarray(approach, float), np.asarray(closing, float)
    R = np.column_stack([x, y, np.cross(x, y)])
    p = np.asarray(position, float)
    return Grasp.from_dict(
        {
            "rank": rank,
            "score": score,
            "position": p.tolist(),
            "orientation": [0, 0, 0, 1],
            "rotation": R.tolist(),
            "width": width,
            "approach": x.tolist(),
            "closing": y.tolist(),
            "contacts": [(p - width / 2 * y).tolist(), (p + width / 2 * y).tolist()],
            "task_value": 0.9,
            "uncertainty": 0.1,
        }
    )


PG70 = GRIPPERS["pg70"].to_dict()  # a Result's gripper object, as the pipeline writes it


def test_gripper_glyph_is_true_to_size() -> None:
    # Approach straight down onto a point, closing along world x, 4 cm wide.
    g = _grasp(0, 0.8, [0.1, 0.2, 0.3], [0, 0, -1], [1, 0, 0], 0.04)
    shape = HandShape.from_gripper(PG70)
    segs = gripper_segments(g.position, g.rotation, g.width, shape)
    assert segs.shape == (SEGMENTS, 2, 3)
    left, right, tip_left, tip_right, face, back, side_left, side_right, roll = segs
    # Each contact lies on its finger; the fingers are 6 cm long and reach 1 cm (half the pad) past it.
    for finger, contact in ((left, g.contacts[0]), (right, g.contacts[1])):
        a, b = finger
        t = np.dot(contact - a, b - a) / np.dot(b - a, b - a)
        assert 0 < t < 1 and np.allclose(a + t * (b - a), contact)
        assert np.linalg.norm(b - a) == pytest.approx(0.06)
        assert b[2] == pytest.approx(0.3 - 0.01)  # the tip, below the grasp centre (approach is -z)
    for pad, finger in ((tip_left, left), (tip_right, right)):  # the pads' breadth, along z = x cross y
        assert np.linalg.norm(pad[1] - pad[0]) == pytest.approx(0.03) and np.allclose(pad.mean(0), finger[1])
    # The palm face 5 cm above the centre (6 cm finger minus the 1 cm past the contacts), its box
    # 9.5 cm wide along the closing axis and 8.5 cm deep along the approach.
    assert np.allclose(face.mean(axis=0), [0.1, 0.2, 0.35])
    assert np.linalg.norm(face[1] - face[0]) == pytest.approx(0.095)
    assert np.allclose(back.mean(axis=0), [0.1, 0.2, 0.435])
    for side in (side_left, side_right):
        assert np.linalg.norm(side[1] - side[0]) == pytest.approx(0.085)
    assert np.linalg.norm(roll[1] - roll[0]) == pytest.approx(0.0375)  # half the palm's height
    with pytest.raises(ValueError):
        gripper_segments(np.zeros(2), np.eye(3), 0.04, shape)


def test_glyph_size_follows_the_result_gripper() -> None:
    franka = GRIPPERS["franka"].to_dict()
    g = _grasp(0, 0.8, [0, 0, 0], [1, 0, 0], [0, 1, 0], 0.05)
    segs = gripper_segments(g.position, g.rotation, g.width, HandShape.from_gripper(franka))
    assert np.linalg.norm(segs[0, 1] - segs[0, 0]) == pytest.approx(0.054)
    assert np.linalg.norm(segs[4, 1] - segs[4, 0]) == pytest.approx(0.204)
    # A Result stored before the service reported dimensions: the PG-70's, scaled to its opening.
    old = HandShape.from_gripper({"name": "x", "max_width": 0.035, "convention": ""})
    assert old.finger_length == pytest.approx(0.03) and old.palm_width == pytest.approx(0.0475)
    scaled = HandShape.from_gripper({"max_width": 0.07})
    assert np.allclose(astuple(scaled), astuple(HandShape.from_gripper(PG70)))


def test_all_glyphs_colour_by_score_and_mark_the_selection() -> None:
    grasps = [
        _grasp(i, s, [0, 0, 0.1 * i], [1, 0, 0], [0, 1, 0], 0.05) for i, s in enumerate([0.9, 0.45, 0.1])
    ]
    segs, colors = grasps_segments(grasps, HandShape.from_gripper(PG70), selected=1)
    n = SEGMENTS
    assert segs.shape == (3 * n, 2, 3) and colors.shape == (3 * n, 2, 3)
    assert colors[0, 0].tolist() == [68, 1, 84]  # the best grasp is drawn dark
    assert (colors[n : 2 * n] == [230, 30, 30]).all()  # the selected one red
    assert not (colors[: n] == [230, 30, 30]).all()
    assert score_colors([]).shape == (0, 3)
    empty_segs, empty_colors = grasps_segments([], HandShape.from_gripper(PG70))
    assert empty_segs.shape == (0, 2, 3) and empty_colors.shape == (0, 2, 3)
