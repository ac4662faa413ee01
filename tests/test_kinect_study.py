"""The error study's IoU (tools/kinect_errors.py) against closed forms."""

import math
import sys
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import settings as hsettings
from hypothesis import strategies as st

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tools"))
from kinect_errors import upright_iou  # noqa: E402


def test_iou_of_shifted_and_turned_boxes_matches_the_closed_form():
    """Two unit cubes shifted by 0.5 along x: 0.5 / 1.5; a square turned 45 degrees on itself: the
    octagon's area (2 (sqrt 2 - 1)) over the union; boxes apart: 0."""
    assert upright_iou([0, 0, 0], 0, [1, 1, 1], [0.5, 0, 0], 0, [1, 1, 1]) == pytest.approx(1 / 3)
    octagon = 2 * (math.sqrt(2) - 1)
    assert upright_iou([0, 0, 0], 0, [1, 1, 1], [0, 0, 0], math.pi / 4, [1, 1, 1]) == pytest.approx(
        octagon / (2 - octagon)
    )
    assert upright_iou([0, 0, 0], 0, [1, 1, 1], [3, 0, 0], 0.3, [1, 1, 1]) == 0.0
    assert upright_iou([0, 0, 0], 0, [1, 1, 1], [0, 0, 0.5], 0, [1, 1, 1]) == pytest.approx(1 / 3)


@hsettings(max_examples=40, deadline=None)
@given(x=st.floats(-0.3, 0.3), y=st.floats(-0.3, 0.3), yaw=st.floats(-3.1, 3.1), w=st.floats(0.05, 0.5))
def test_iou_is_symmetric_at_most_one_and_one_on_itself(x, y, yaw, w):
    """IoU(a, b) = IoU(b, a) in [0, 1], and a box with itself has IoU 1."""
    a, b = ([0, 0, 0], 0.2, [0.3, 0.2, 0.1]), ([x, y, 0.02], yaw, [w, 0.1, 0.1])
    forward, backward = upright_iou(*a, *b), upright_iou(*b, *a)
    assert forward == pytest.approx(backward, abs=1e-9) and -1e-12 <= forward <= 1 + 1e-12
    assert upright_iou(*b, *b) == pytest.approx(1.0)


def test_greedy_match_pairs_nearest_first_within_the_radius_each_box_once():
    """Two objects 3 cm and 5 cm from one box: the nearer gets it, the other the next box within 10 cm;
    an object with no box within 10 cm gets none."""
    from kinect_errors import greedy_match

    centres = [(0.0, 0.0, 0.0), (0.08, 0.0, 0.0), (1.0, 1.0, 1.0)]
    boxes = [("a", (0.03, 0.0, 0.0)), ("b", (0.08, 0.09, 0.0)), ("c", (1.2, 1.0, 1.0))]
    # a is 3 cm from object 0 and 5 cm from object 1; b is 9 cm from object 1; c is 20 cm from object 2.
    assert greedy_match(centres, boxes) == {0: "a", 1: "b"}
    assert greedy_match(centres, boxes, within_m=0.25) == {0: "a", 1: "b", 2: "c"}
    assert greedy_match(centres, []) == {}


def test_tracking_keeps_each_objects_box_and_counts_the_checks_it_moved():
    """tools/kinect_tracking.py on a made-up trace: a bottle that rises 5 cm from t = 0.2 s keeps box
    kinect_3 until 0.3 s and has none after; the plane box is never an object's."""
    from kinect_tracking import summarize, track_objects

    heights = [0.0, 0.0, 0.05, 0.05, 0.05]
    trace = [(0.1 * k, False, {"bottle": (0.5, 0.0, z)}, None) for k, z in enumerate(heights)]
    samples = [
        (
            0.1 * k,
            [("kinect_plane", (0.5, 0.0, 0.0), (1, 1, 0.1))]
            + ([("kinect_3", (0.5, 0.01, z), (0.04,) * 3)] if k < 4 else []),
        )
        for k, z in enumerate(heights)
    ]
    tracks = track_objects(trace, samples, ["bottle"])
    assert tracks["bottle"]["box"] == ["kinect_3"] * 4 + [None]
    row = summarize(tracks)["bottle"]
    assert row["checks"] == 5 and row["with_a_box"] == 4 and row["identities"] == ["kinect_3"]
    assert row["centre_error_mm"]["median"] == pytest.approx(10.0) and row["checks_moved"] == 3
    assert row["with_a_box_moved"] == 2 and row["moved_from_s"] == pytest.approx(0.2)
