"""PointCloud2 decoding (perception/pointcloud2.py): the drivers' layout round-trips, garbage is refused by name."""

import copy

import numpy as np
import pytest

from drake_baxter.errors import ConfigurationError
from drake_baxter.perception.pointcloud2 import (
    FLOAT32,
    REFUSAL_REASONS,
    CloudRefused,
    cloud_from_pointcloud2,
    pointcloud2_fields,
)


def _cloud():
    rng = np.random.default_rng(0)
    points = rng.uniform(-1, 1, (50, 3)).astype(np.float32)
    points[::7] = np.nan  # no return
    return points


def test_round_trip_keeps_points_and_nan():
    """Encoded and decoded, the points come back exactly (float32), NaN rows included."""
    points = _cloud()
    back = cloud_from_pointcloud2(pointcloud2_fields(points))
    assert np.array_equal(np.isnan(back), np.isnan(points))
    assert np.array_equal(back[~np.isnan(back)], points[~np.isnan(points)].astype(float))


def test_big_endian_and_padded_rows_and_reordered_fields():
    """A big-endian message with padded rows and the fields in another order decodes to the same points."""
    points = _cloud()[:12]
    message = pointcloud2_fields(points)
    packed = np.zeros((3, 4, 6), dtype=">f4")  # 3 rows of 4 points, 24-byte points, z y x order
    packed[:, :, 0], packed[:, :, 2], packed[:, :, 4] = (
        points[:, 2].reshape(3, 4),
        points[:, 1].reshape(3, 4),
        points[:, 0].reshape(3, 4),
    )
    rows = np.zeros((3, 4 * 24 + 8), dtype=np.uint8)
    rows[:, :96] = np.frombuffer(packed.tobytes(), dtype=np.uint8).reshape(3, 96)
    message.height, message.width, message.point_step, message.row_step = 3, 4, 24, 104
    message.is_bigendian, message.data = True, rows.tobytes()
    for field, offset in zip(message.fields, (16, 8, 0)):
        field.offset = offset
    back = cloud_from_pointcloud2(message)
    assert np.array_equal(np.nan_to_num(back, nan=9.0), np.nan_to_num(points.astype(float), nan=9.0))


def _broken(change):
    message = pointcloud2_fields(_cloud())
    change(message)
    return message


@pytest.mark.parametrize(
    "change, words, reason",
    [
        (lambda m: setattr(m, "fields", m.fields[:2]), "no field z", "missing_field"),
        (lambda m: setattr(m.fields[0], "datatype", 8), "field x must be one FLOAT32", "bad_field"),
        (lambda m: setattr(m.fields[1], "offset", 2), "overlap", "overlapping_fields"),
        (lambda m: setattr(m.fields[2], "offset", 14), "does not fit", "bad_field"),
        (lambda m: setattr(m, "data", m.data[:-1]), "bytes of data", "truncated"),
        (lambda m: setattr(m, "width", 10**9), "points is not in", "absurd_size"),
        (lambda m: setattr(m, "row_step", 3), "bytes of data", "truncated"),
        (lambda m: delattr(m, "point_step"), "not a PointCloud2", "not_a_cloud"),
        (lambda m: setattr(m, "data", np.array([np.inf, 0, 0, 0] * 50, "<f4").tobytes()), "infinite", "non_finite"),
    ],
)
def test_garbage_is_refused_by_name(change, words, reason):
    """Wrong fields, types, offsets, sizes, missing attributes and infinite coordinates: one error each, with
    the reason a subscriber counts it under."""
    with pytest.raises(ConfigurationError, match=words) as refused:
        cloud_from_pointcloud2(_broken(change), what="/camera/depth_registered/points")
    assert isinstance(refused.value, CloudRefused) and refused.value.reason == reason
    assert reason in REFUSAL_REASONS


def test_a_real_sensor_msgs_message_decodes():
    """A genuine sensor_msgs/PointCloud2 (Debian's ROS 1 Python messages) built from the same fields decodes."""
    from drake_baxter.ros.messages import RosUnavailableError, ensure_ros_python

    try:
        ensure_ros_python(("genpy", "sensor_msgs"))
    except RosUnavailableError as error:
        pytest.skip(str(error))
    from sensor_msgs import msg

    fields = pointcloud2_fields(_cloud())
    message = msg.PointCloud2(
        height=fields.height,
        width=fields.width,
        is_bigendian=False,
        point_step=16,
        row_step=fields.row_step,
        data=fields.data,
        is_dense=False,
        fields=[msg.PointField(name=f.name, offset=f.offset, datatype=FLOAT32, count=1) for f in fields.fields],
    )
    assert cloud_from_pointcloud2(copy.deepcopy(message)).shape == (50, 3)
