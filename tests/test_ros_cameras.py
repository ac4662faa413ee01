"""Baxter's camera topics (issue 22, item 4): the Image codec, the refusals, and fake-baxter's topics.

The codec's references are the byte layouts the ROS encodings name (sensor_msgs image_encodings:
bgra8 is blue, green, red, alpha bytes per pixel) and the published md5sums of sensor_msgs/Image and
CameraInfo (the same in every ROS 1 distribution). The topic test runs ``fake-baxter`` on a private
roscore and compares the image on each topic with the same camera rendered by a held-still robot
station of the same scenario (stations/robot.held_robot_station): a second, independent render.
"""

import contextlib
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from ros_nodes import FAKE_BAXTER_RAN, node_on_private_roscore

from drake_baxter.perception.ros_image import (
    ENCODINGS,
    MAX_IMAGE_HEIGHT,
    MAX_IMAGE_WIDTH,
    ImageMessageError,
    image_fields,
    rgb_from_image,
)
from drake_baxter.ros.camera_bridge import (
    CameraImageInbox,
    CameraImageReceiver,
    camera_info_fields,
    with_baxter_cameras,
)
from drake_baxter.scenario import CAMERA_NAMES, load_scenario

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = ROOT / "diagrams" / "teleop_dual.yaml"
#: Published md5sums (ROS 1, every distribution since Groovy).
KNOWN_MD5 = {
    "sensor_msgs/Image": "060021388200f6f0f447d0fcd9c64743",
    "sensor_msgs/CameraInfo": "c9a58c1b0b154e0e6da7578cb991d214",
    "sensor_msgs/RegionOfInterest": "bdb633039d588fcccb441a4d43ccfe09",
}


def _rgba(height, width, seed=0):
    return np.random.default_rng(seed).integers(0, 256, (height, width, 4), dtype=np.uint8)


def test_bgra8_bytes_are_blue_green_red_alpha():
    """A bgra8 image's bytes per pixel are B, G, R, 255 of the RGBA image (image_encodings' layout)."""
    rgba = np.array([[[10, 20, 30, 7], [40, 50, 60, 8]]], dtype=np.uint8)
    fields = image_fields(rgba, "bgra8")
    assert (fields.height, fields.width, fields.step, fields.is_bigendian) == (1, 2, 8, 0)
    assert fields.data == bytes([30, 20, 10, 255, 60, 50, 40, 255])


@settings(max_examples=40, deadline=None)
@given(st.sampled_from(sorted(set(ENCODINGS) - {"mono8"})), st.integers(1, 40), st.integers(1, 40), st.integers(0, 99))
def test_encode_then_decode_gives_the_colours_back(encoding, height, width, seed):
    """Every colour encoding decodes to the RGB it was made from (hypothesis)."""
    rgba = _rgba(height, width, seed)
    np.testing.assert_array_equal(rgb_from_image(image_fields(rgba, encoding)), rgba[:, :, :3])


def test_padded_rows_and_mono8_decode():
    """A step longer than the row skips the padding; mono8 is its grey in R, G and B."""
    rows = np.arange(2 * 6, dtype=np.uint8).reshape(2, 6)  # 2 rows of 5 pixels + 1 padding byte
    message = SimpleNamespace(height=2, width=5, encoding="mono8", is_bigendian=0, step=6, data=rows.tobytes())
    rgb = rgb_from_image(message)
    assert rgb.shape == (2, 5, 3)
    np.testing.assert_array_equal(rgb[:, :, 1], rows[:, :5])
    np.testing.assert_array_equal(rgb[:, :, 0], rgb[:, :, 2])


def _good(**changes):
    fields = vars(image_fields(_rgba(4, 6), "bgra8"))
    fields.update(changes)
    return SimpleNamespace(**fields)


@pytest.mark.parametrize(
    ("changes", "reason"),
    [
        ({"encoding": "yuv422"}, "wrong_encoding"),
        ({"encoding": "32FC1"}, "wrong_encoding"),
        ({"encoding": ""}, "wrong_encoding"),
        ({"width": 0, "step": 0, "data": b""}, "bad_size"),
        ({"height": 0, "data": b""}, "bad_size"),
        ({"width": MAX_IMAGE_WIDTH + 1}, "bad_size"),
        ({"height": MAX_IMAGE_HEIGHT + 1}, "bad_size"),
        ({"width": 2**31, "height": 2**31}, "bad_size"),
        ({"step": 23}, "bad_step"),
        ({"step": 24 + 65}, "bad_step"),
        ({"data": bytes(95)}, "bad_length"),
        ({"data": bytes(97)}, "bad_length"),
        ({"data": b""}, "bad_length"),
        ({"is_bigendian": 2}, "bad_value"),
        ({"height": "four"}, "bad_value"),
        ({"data": [1000] * 96}, "bad_value"),
        ({"data": None}, "bad_value"),
    ],
)
def test_malformed_images_are_refused_by_reason(changes, reason):
    """Wrong encodings, absurd or zero sizes, a step or data length that do not fit: each a named error."""
    with pytest.raises(ImageMessageError, match=reason):
        rgb_from_image(_good(**changes), "test")


def test_a_message_without_fields_and_a_wrong_size_are_refused():
    """Something that is not an Image, and an image of another size than the camera's, are refused."""
    with pytest.raises(ImageMessageError, match="bad_value"):
        rgb_from_image(object())
    with pytest.raises(ImageMessageError, match="wrong_size: .*6 x 4 pixels, the camera is set to 320 x 200"):
        rgb_from_image(_good(), "test", size=(320, 200))


def test_the_inbox_counts_refusals_and_keeps_the_good_images():
    """Garbage on the topic is counted by reason and never replaces the last good image."""
    inbox = CameraImageInbox("head_camera", 6, 4)
    good = _good()
    inbox(good)
    for changes in ({"encoding": "yuv422"}, {"data": b"x"}, {"width": 7}, {"step": 1}):
        inbox(_good(**changes))
    assert inbox.accepted == 1 and inbox.rejected == 4
    assert dict(inbox.rejects) == {"wrong_encoding": 1, "bad_length": 1, "wrong_size": 1, "bad_step": 1}
    count, rgb = inbox.latest.take()
    assert count == 1
    np.testing.assert_array_equal(rgb, rgb_from_image(good))


def test_the_receiver_offers_the_newest_image_on_the_station_port():
    """CameraImageReceiver's camera.{name}.rgb is blank until an image, then that image (alpha 255),
    with its frames and refused counts."""
    inbox = CameraImageInbox("head_camera", 6, 4)
    receiver = CameraImageReceiver({"head_camera": (inbox, 20.0)})
    context = receiver.CreateDefaultContext()
    from pydrake.systems.analysis import Simulator

    simulator = Simulator(receiver, context)
    simulator.AdvanceTo(0.01)
    port = receiver.GetOutputPort("camera.head_camera.rgb")
    assert not port.Eval(context).data.any()
    rgba = _rgba(4, 6, 3)
    inbox(SimpleNamespace(**vars(image_fields(rgba, "bgra8"))))
    inbox(_good(encoding="bad"))
    simulator.AdvanceTo(0.06)
    data = port.Eval(context).data
    np.testing.assert_array_equal(data[:, :, :3], rgba[:, :, :3])
    assert (data[:, :, 3] == 255).all()
    assert receiver.GetOutputPort("camera.head_camera.frames").Eval(context)[0] == 1
    assert receiver.GetOutputPort("camera.head_camera.rejected").Eval(context)[0] == 1


def test_image_messages_carry_the_published_md5sums():
    """Our sensor_msgs/Image, CameraInfo and RegionOfInterest have ROS's published md5sums."""
    from drake_baxter.ros import messages

    for msg_type, md5 in KNOWN_MD5.items():
        assert messages.md5sum(msg_type) == md5, msg_type
        assert messages.message_class(msg_type)._md5sum == md5, msg_type


def test_camera_info_is_drakes_pinhole():
    """camera_info's K and P hold Drake's focal lengths and principal point; R the identity."""
    from drake_baxter.stations.cameras import camera_info

    scenario = with_baxter_cameras(load_scenario(None))
    config = scenario.cameras[0]
    info = camera_info(config)
    fields = camera_info_fields(info)
    K = np.reshape(fields["K"], (3, 3))
    np.testing.assert_allclose(K, info.intrinsic_matrix(), rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.reshape(fields["P"], (3, 4))[:, :3], K, atol=0)
    assert (fields["width"], fields["height"]) == (config.width, config.height)


def test_fake_baxter_cameras_are_the_three_or_none():
    """fake-baxter's default is the scenario's cameras, else the three at their defaults; off: none."""
    scenario = load_scenario(None)
    assert [c.name for c in with_baxter_cameras(scenario).cameras] == list(CAMERA_NAMES)
    assert with_baxter_cameras(scenario, on=False).cameras == []
    one = load_scenario(None, overlay="cameras: [{name: head_camera, width: 64, height: 48}]")
    assert [(c.name, c.width) for c in with_baxter_cameras(one).cameras] == [("head_camera", 64)]
    assert scenario.cameras == []  # the caller's scenario is not changed


# --- fake-baxter on a private roscore -----------------------------------------------------------------


@contextlib.contextmanager
def _fake_baxter(home: Path, *extra):
    """(master URI, environment) of a fake-baxter of SCENARIO on its own roscore."""
    argv = ["fake-baxter", "--scenario", str(SCENARIO), "--duration", "300", *extra]
    with node_on_private_roscore(home, argv, ready=FAKE_BAXTER_RAN) as (env, _, uri):
        yield uri, env


#: A client process: one image and camera_info of each camera, the topics' types, into an npz.
CLIENT = """
import json, sys
import numpy as np
from drake_baxter.ros import messages
from drake_baxter.ros.camera_bridge import camera_info_topic, camera_topic
from drake_baxter.ros.node import start_node
rospy = start_node("camera_client")
names, out = sys.argv[1].split(","), {}
Image, Info = messages.message_class("sensor_msgs/Image"), messages.message_class("sensor_msgs/CameraInfo")
out["types"] = np.array(json.dumps(dict(rospy.get_published_topics())))
for name in names if names != [""] else []:
    image = rospy.wait_for_message(camera_topic(name), Image, timeout=60)
    info = rospy.wait_for_message(camera_info_topic(name), Info, timeout=30)
    out[name + ".meta"] = np.array(json.dumps({"encoding": image.encoding, "width": image.width, "height": image.height,
        "step": image.step, "is_bigendian": image.is_bigendian, "frame_id": image.header.frame_id,
        "md5": image._md5sum, "info_md5": info._md5sum, "info_size": [info.width, info.height], "K": list(info.K)}))
    out[name + ".data"] = np.frombuffer(image.data, dtype=np.uint8)
np.savez(sys.argv[2], **out)
rospy.signal_shutdown("done")
"""


def _client(env, names, out: Path) -> dict:
    """Runs CLIENT for ``names``; its npz."""
    result = subprocess.run(
        [sys.executable, "-c", CLIENT, ",".join(names), str(out)],
        env=env,
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=180,
        check=False,
    )
    assert result.returncode == 0, result.stdout[-2000:] + result.stderr[-3000:]
    return dict(np.load(out))


@pytest.fixture(scope="module")
def fake(tmp_path_factory):
    """One fake-baxter of diagrams/teleop_dual.yaml with its three cameras, on a private roscore."""
    with _fake_baxter(tmp_path_factory.mktemp("ros_cameras")) as running:
        yield running


def _expected_renders(scenario) -> dict:
    """Each camera rendered by a second, held-still station at q0 (its sensor's own port: the held
    frame at t = 0 is blank)."""
    from drake_baxter.stations.robot import held_robot_station

    diagram, station, context = held_robot_station(scenario)
    renders = {}
    for config in scenario.cameras:
        sensor = station.GetSubsystemByName(f"camera.{config.name}")
        renders[config.name] = (
            sensor.color_image_output_port().Eval(sensor.GetMyContextFromRoot(context)).data[:, :, :3]
        )
    return renders


def _assert_same_render(rgb, expected, name):
    differ = np.any(rgb != expected, axis=2)
    # The arms settle under their PD from q0 (micrometres): an edge pixel may turn.
    assert differ.mean() < 0.002, (name, int(differ.sum()))
    assert rgb.std() > 5, name  # not a blank frame


@pytest.mark.slow
def test_fake_baxter_publishes_the_rendered_cameras(fake, tmp_path):
    """Each /cameras/{name}/image is a bgra8 sensor_msgs/Image of the camera's size (ROS's md5sums) whose
    pixels equal the same camera rendered by a held-still station at q0; camera_info is its pinhole."""
    import json

    from drake_baxter.ros.camera_bridge import camera_info_topic, camera_topic
    from drake_baxter.stations.cameras import camera_info

    scenario = with_baxter_cameras(load_scenario(SCENARIO))
    expected = _expected_renders(scenario)
    got = _client(fake[1], [c.name for c in scenario.cameras], tmp_path / "images.npz")
    types = json.loads(str(got["types"]))
    for config in scenario.cameras:
        name = config.name
        assert types[camera_topic(name)] == "sensor_msgs/Image"
        assert types[camera_info_topic(name)] == "sensor_msgs/CameraInfo"
        meta = json.loads(str(got[f"{name}.meta"]))
        assert meta["md5"] == KNOWN_MD5["sensor_msgs/Image"] and meta["info_md5"] == KNOWN_MD5["sensor_msgs/CameraInfo"]
        assert (meta["encoding"], meta["width"], meta["height"], meta["step"], meta["frame_id"]) == (
            "bgra8",
            config.width,
            config.height,
            4 * config.width,
            name,
        )
        data = got[f"{name}.data"]
        assert data.size == meta["step"] * meta["height"]
        rgb = rgb_from_image(
            SimpleNamespace(
                data=data.tobytes(), **{k: meta[k] for k in ("encoding", "width", "height", "step", "is_bigendian")}
            ),
            size=(config.width, config.height),
        )
        _assert_same_render(rgb, expected[name], name)
        assert meta["info_size"] == [config.width, config.height]
        np.testing.assert_allclose(np.reshape(meta["K"], (3, 3)), camera_info(config).intrinsic_matrix(), atol=1e-9)


@pytest.mark.slow
def test_fake_baxter_without_cameras_publishes_none(tmp_path):
    """fake-baxter --no-cameras advertises no camera topic."""
    import json

    with _fake_baxter(tmp_path, "--no-cameras") as (uri, env):
        got = _client(env, [], tmp_path / "none.npz")
    topics = json.loads(str(got["types"]))
    assert "/robot/joint_states" in topics and not [t for t in topics if t.startswith("/cameras/")]


#: A client process: the ROS robot station's camera ports, and a receiver fed a real Baxter's topics
#: plus garbage this client publishes on the head camera's topic; its images and counts into an npz.
STATION_CLIENT = """
import json, sys, time
import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from drake_baxter.ros import messages
from drake_baxter.ros.baxter_bridge import make_ros_robot_station
from drake_baxter.ros.camera_bridge import add_camera_receiver, camera_topic, with_baxter_cameras
from drake_baxter.ros.node import start_node
from drake_baxter.scenario import load_scenario
from drake_baxter.stations.timing import plan_timing
rospy = start_node("camera_station_client")
scenario = with_baxter_cameras(load_scenario(sys.argv[1]))
station, _ = make_ros_robot_station(scenario, plan_timing(scenario), rospy)
out = {"station_ports": np.array(json.dumps([station.get_output_port(i).get_name()
                                             for i in range(station.num_output_ports())]))}
builder = DiagramBuilder()
inboxes = add_camera_receiver(builder, scenario.cameras, rospy)
diagram = builder.Build()
simulator = Simulator(diagram)
simulator.set_target_realtime_rate(1.0)
Image = messages.message_class("sensor_msgs/Image")
garbage = rospy.Publisher(camera_topic("head_camera"), Image, queue_size=10)
deadline = time.monotonic() + 30
while garbage.get_num_connections() < 1 and time.monotonic() < deadline:
    time.sleep(0.05)
simulator.AdvanceTo(1.0)
bad = [Image(height=200, width=320, encoding="yuv422", step=640, data=bytes(640 * 200)),
       Image(height=200, width=320, encoding="bgra8", step=1280, data=bytes(1000)),
       Image(height=0, width=0, encoding="bgra8", step=0, data=b""),
       Image(height=100, width=160, encoding="bgra8", step=640, data=bytes(640 * 100)),
       Image(height=200, width=320, encoding="bgra8", step=4, data=bytes(800))]
for message in bad:
    garbage.publish(message)
    simulator.AdvanceTo(simulator.get_context().get_time() + 0.3)
simulator.AdvanceTo(simulator.get_context().get_time() + 0.5)
context = simulator.get_context()
for config in scenario.cameras:
    name = config.name
    out[name + ".rgb"] = diagram.GetOutputPort(f"camera.{name}.rgb").Eval(context).data.copy()
    out[name + ".counts"] = np.array([diagram.GetOutputPort(f"camera.{name}.frames").Eval(context)[0],
                                      diagram.GetOutputPort(f"camera.{name}.rejected").Eval(context)[0]])
    out[name + ".rejects"] = np.array(json.dumps(dict(inboxes[name].rejects)))
np.savez(sys.argv[2], **out)
rospy.signal_shutdown("done")
"""


@pytest.mark.slow
def test_a_ros_robot_station_shows_the_robots_cameras_and_counts_garbage(fake, tmp_path):
    """The ROS robot station exports camera.{name}.rgb; fed by a Baxter's topics they hold its rendered
    images; garbage on a topic (a wrong encoding, a short data, a zero size, another size, a short step)
    is refused and counted by reason, the last good image kept."""
    import json

    scenario = with_baxter_cameras(load_scenario(SCENARIO))
    result = subprocess.run(
        [sys.executable, "-c", STATION_CLIENT, str(SCENARIO), str(tmp_path / "station.npz")],
        env=fake[1],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=240,
        check=False,
    )
    assert result.returncode == 0, result.stdout[-2000:] + result.stderr[-3000:]
    got = dict(np.load(tmp_path / "station.npz"))
    ports = json.loads(str(got["station_ports"]))
    for config in scenario.cameras:
        assert {f"camera.{config.name}.{kind}" for kind in ("rgb", "frames", "rejected")} <= set(ports)
    expected = _expected_renders(scenario)
    for config in scenario.cameras:
        name = config.name
        rgba = got[f"{name}.rgb"]
        assert rgba.shape == (config.height, config.width, 4) and (rgba[:, :, 3] == 255).all()
        _assert_same_render(rgba[:, :, :3], expected[name], name)
        frames, rejected = got[f"{name}.counts"]
        assert frames >= 1, name  # how many is the machine's speed, not checked
        rejects = json.loads(str(got[f"{name}.rejects"]))
        if name == "head_camera":
            assert rejects == {"wrong_encoding": 1, "bad_length": 1, "bad_size": 1, "wrong_size": 1, "bad_step": 1}
            assert rejected == 5
        else:
            assert rejects == {} and rejected == 0
