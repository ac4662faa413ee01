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
