"""The Kinect's depth error model (perception/kinect_model.py), its system (systems/kinect_depth.py) and
its scenario section."""

import math

import numpy as np
import pytest
from pydrake.common.value import AbstractValue
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantValueSource
from pydrake.systems.sensors import ImageDepth32F, ImageRgba8U

from drake_baxter.errors import ConfigurationError
from drake_baxter.perception.kinect_model import (
    KinectModel,
    depth_sigma_m,
    edge_mask,
    focal_length_px,
    kinect_depth,
    look_at_rpy,
    quantisation_step_m,
)
from drake_baxter.scenario import load_scenario
from drake_baxter.systems.kinect_depth import KinectDepth

DEPTHS_M = (1.0, 2.0, 3.0, 4.0)
#: Pixels per depth in the statistics tests: the sample std's relative standard error is 1/sqrt(2 n) = 0.5 %.
N = 20_000


def _flat(z: float, n: int = N) -> np.ndarray:
    return np.full((1, n), z, dtype=np.float32)


def _no_invalidation(**changes) -> KinectModel:
    """The model with the edge and range cuts out of the way (a flat image at one depth)."""
    return KinectModel(min_depth_m=0.1, max_depth_m=20.0, edge_width_px=0, **changes)


def test_focal_length_and_resolution_match_the_published_numbers():
    """f from the 57 degree field is 589.4 px; m/(f b) = 2.83e-3 per raw unit is within 2 % of a measured fit
    of 1/Z against the raw disparity (2.883e-3 /m per unit: the OpenKinect wiki's talk page, a target moved by a
    CNC machine from 0.6 to 2 m) and within 10 % of the OpenKinect driver's conversion (3.071e-3); the step at
    1 m is 2.8 mm."""
    model = KinectModel()
    assert focal_length_px() == pytest.approx(320.0 / math.tan(math.radians(28.5)))
    assert model.unit_per_fb == pytest.approx(1.0 / (8 * focal_length_px() * 0.075))
    assert model.unit_per_fb == pytest.approx(2.883e-3, rel=0.02)
    assert model.unit_per_fb == pytest.approx(3.0711016e-3, rel=0.10)
    assert quantisation_step_m(1.0, model) == pytest.approx(2.83e-3, rel=0.01)
    assert depth_sigma_m(5.0, model) == pytest.approx(0.04, rel=0.01)  # "about 4 cm at the maximum range"


@pytest.mark.parametrize("z", DEPTHS_M)
def test_noise_std_grows_with_the_square_of_the_distance(z):
    """Without quantisation, the sample std at depth Z is sigma_Z = (m/(f b)) Z^2 sigma_d (within 3 %, six
    standard errors) and the mean is Z (within 4 standard errors of the mean)."""
    model = _no_invalidation(disparity_unit_px=0.0)
    # Unquantised, the disparity is in pixels: sigma_d in px, sigma_Z = Z^2 sigma_d / (f b).
    depth = kinect_depth(_flat(z), model, np.random.default_rng(1)).astype(float)
    sigma = z * z * model.sigma_disparity / (model.focal_px * model.baseline_m)
    assert depth_sigma_m(z, model) == pytest.approx(sigma)
    assert np.std(depth) == pytest.approx(sigma, rel=0.03)
    assert abs(np.mean(depth) - z) < 4 * sigma / math.sqrt(N) + 2 * sigma**2 / z  # + the 1/d curvature bias


@pytest.mark.parametrize("z", DEPTHS_M)
def test_quantisation_puts_depths_on_the_disparity_grid(z):
    """Without noise every depth is f b / (m k) for a whole k, the nearest such level to Z, and the gap to the
    next level is the quantisation step (m/(f b)) Z^2 to first order."""
    model = _no_invalidation(sigma_disparity=0.0)
    depth = float(kinect_depth(_flat(z, 1), model, np.random.default_rng(0))[0, 0])
    k = 1.0 / (model.unit_per_fb * depth)
    assert k == pytest.approx(round(k), abs=1e-3)
    assert abs(depth - z) <= 0.5 * quantisation_step_m(z, model) * 1.01
    next_level = 1.0 / (model.unit_per_fb * (round(k) - 1))
    assert next_level - depth == pytest.approx(quantisation_step_m(depth, model), rel=3 * model.unit_per_fb * z)


@pytest.mark.parametrize("z", DEPTHS_M)
def test_quantised_noise_std_follows_sheppards_correction(z):
    """With both, the std is (m/(f b)) Z^2 sqrt(sigma_d^2 + 1/12) (a Gaussian rounded to unit steps,
    Sheppard's correction), within 3 %."""
    model = _no_invalidation()
    depth = kinect_depth(_flat(z), model, np.random.default_rng(2)).astype(float)
    expected = model.unit_per_fb * z * z * math.sqrt(model.sigma_disparity**2 + 1.0 / 12.0)
    assert np.std(depth) == pytest.approx(expected, rel=0.03)


def test_out_of_range_edges_and_dark_surfaces_are_invalid():
    """Zero depth out of [0.8, 4] m, within edge_width_px of a depth step, where nothing is seen (inf) and on
    a colour darker than dark_luminance; elsewhere a depth near the ideal one."""
    model = KinectModel(edge_width_px=2)
    depth = np.full((40, 40), 2.0, dtype=np.float32)
    depth[:, 20:] = 1.0  # a step between columns 19 and 20
    depth[0:3, 0:3] = 0.5  # too near
    depth[37:, 37:] = 5.0  # too far
    depth[37:, 0:3] = np.inf  # nothing seen
    rgba = np.full((40, 40, 4), 200, dtype=np.uint8)
    rgba[10:14, 5:9, :3] = 5  # a black patch
    out = kinect_depth(depth, model, np.random.default_rng(0), rgba)
    assert np.all(out[0:3, 0:3] == 0) and np.all(out[37:, 37:] == 0) and np.all(out[37:, 0:3] == 0)
    assert np.all(out[:, 18:22] == 0)  # two pixels either side of the step
    assert np.all(out[10:14, 5:9] == 0)
    assert np.all(out[20:30, 10:16] > 0) and np.all(np.abs(out[20:30, 10:16] - 2.0) < 0.05)
    assert not np.any(out[20:30, 23:34] == 0)


def test_edge_mask_width():
    """The band around one step is 2 x width pixels wide (width on each side)."""
    depth = np.ones((5, 12))
    depth[:, 6:] = 2.0
    for width in (1, 2, 3):
        assert np.flatnonzero(edge_mask(depth, 0.05, width)[2]).tolist() == list(range(6 - width, 6 + width))


def test_look_at_points_the_optical_axis():
    """The camera frame's +z points at the target, its x is horizontal and its y has a downward part."""
    from pydrake.math import RollPitchYaw

    R = RollPitchYaw(look_at_rpy([2.3, 0.0, 0.9], [0.7, 0.0, 0.0])).ToRotationMatrix().matrix()
    direction = np.array([0.7 - 2.3, 0.0, -0.9])
    assert R[:, 2] == pytest.approx(direction / np.linalg.norm(direction))
    assert R[2, 0] == pytest.approx(0.0, abs=1e-12) and R[2, 1] < 0


@pytest.mark.parametrize(
    "field, value",
    [
        ("focal_px", 0.0),
        ("baseline_m", float("nan")),
        ("sigma_disparity", -1.0),
        ("disparity_unit_px", 2.0),
        ("max_depth_m", 0.5),
        ("edge_width_px", 1.5),
        ("dark_luminance", 2.0),
    ],
)
def test_model_refuses_bad_parameters_by_name(field, value):
    """A bad parameter is a ConfigurationError naming it."""
    with pytest.raises(ConfigurationError, match=field):
        KinectModel(**{field: value})


def test_kinect_depth_refuses_bad_images():
    """A depth image that is not H x W, or a colour image of another size, is refused by name."""
    with pytest.raises(ConfigurationError, match="depth_m"):
        kinect_depth(np.zeros((2, 3, 4)), KinectModel(), np.random.default_rng(0))
    with pytest.raises(ConfigurationError, match="rgba"):
        kinect_depth(np.ones((4, 4)), KinectModel(), np.random.default_rng(0), np.zeros((3, 3, 4), np.uint8))


def _depth_diagram_every(image, latency_frames, read_every):
    builder = DiagramBuilder()
    source = builder.AddSystem(ConstantValueSource(AbstractValue.Make(image)))
    kinect = builder.AddNamedSystem(
        "kinect",
        KinectDepth(
            image.width(),
            image.height(),
            KinectModel(edge_width_px=0),
            latency_frames=latency_frames,
            read_every=read_every,
        ),
    )
    builder.Connect(source.get_output_port(), kinect.GetInputPort("depth_image_ideal"))
    builder.ExportOutput(kinect.GetOutputPort("depth_image"), "depth")
    return builder.Build()


@pytest.mark.parametrize("latency_frames", [0, 1, 2, 4])
def test_reading_every_third_frame_gives_the_very_frames_a_reader_at_10_hz_sees(latency_frames):
    """With read_every = 3, a reader sampling at whole multiples of 3 frame periods gets the frame (its
    noise draw: the frame number's) it gets when every frame is taken, while a third of the frames are taken."""
    image = ImageDepth32F(8, 6)
    image.mutable_data[:] = 1.5
    seen, taken = {}, {}
    for every in (1, 3):
        diagram = _depth_diagram_every(image, latency_frames, every)
        simulator = Simulator(diagram)
        context = simulator.get_mutable_context()
        seen[every] = []
        for k in range(1, 6):  # just before the reader's k-th event at 3k frame periods
            simulator.AdvanceTo(3 * k / 30.0 - 1e-4)
            seen[every].append(np.array(diagram.GetOutputPort("depth").Eval(context).data[:, :, 0]))
        kinect = diagram.GetSubsystemByName("kinect")
        taken[every] = kinect.GetMyContextFromRoot(context).get_abstract_state(0).get_value()[1]
    assert all(np.array_equal(a, b) for a, b in zip(seen[1], seen[3]))
    assert any(np.any(frame != 0) for frame in seen[3]) and not np.array_equal(seen[3][-1], seen[3][-2])
    assert (taken[1], taken[3]) == (15, 5)


def _depth_diagram(depth: np.ndarray, latency_frames: int, seed: int = 0):
    h, w = depth.shape
    builder = DiagramBuilder()
    image = ImageDepth32F(w, h)
    image.mutable_data[:, :, 0] = depth
    source = builder.AddSystem(ConstantValueSource(AbstractValue.Make(image)))
    kinect = builder.AddSystem(
        KinectDepth(w, h, KinectModel(edge_width_px=0), seed=seed, latency_frames=latency_frames)
    )
    builder.Connect(source.get_output_port(), kinect.GetInputPort("depth_image_ideal"))
    builder.ExportOutput(kinect.GetOutputPort("depth_image"), "depth")
    return builder.Build()


@pytest.mark.parametrize("latency_frames", [0, 1, 3])
def test_system_latency_and_reproducibility(latency_frames):
    """The first frame (taken at t = 0) comes out latency_frames periods later (before: all zero); two runs
    with one seed give the same frames, another seed others."""

    def frames(seed):
        diagram = _depth_diagram(np.full((6, 8), 1.5, np.float32), latency_frames, seed)
        simulator = Simulator(diagram)
        context = simulator.get_mutable_context()
        out = []
        for k in range(latency_frames + 2):
            simulator.AdvanceTo(k / 30.0 + 1e-4)
            out.append(np.array(diagram.GetOutputPort("depth").Eval(context).data[:, :, 0]))
        return out

    first = frames(0)
    for k in range(latency_frames):
        assert np.all(first[k] == 0)
    assert np.all(np.abs(first[latency_frames] - 1.5) < 0.05)
    assert all(np.array_equal(a, b) for a, b in zip(first, frames(0)))
    assert not np.array_equal(first[-1], frames(1)[-1])


def test_system_refuses_bad_arguments_and_images():
    """Bad sizes, seeds and latencies are refused by name; an input of the wrong size too."""
    with pytest.raises(ConfigurationError, match="latency_frames"):
        KinectDepth(8, 6, KinectModel(), latency_frames=-1)
    with pytest.raises(ConfigurationError, match="width"):
        KinectDepth(0, 6, KinectModel())
    with pytest.raises(ConfigurationError, match="model"):
        KinectDepth(8, 6, "kinect")
    kinect = KinectDepth(8, 6, KinectModel())
    context = kinect.CreateDefaultContext()
    kinect.GetInputPort("depth_image_ideal").FixValue(context, ImageDepth32F(4, 4))
    kinect.GetInputPort("color_image").FixValue(context, ImageRgba8U(8, 6))
    with pytest.raises(ConfigurationError, match="depth_image_ideal is 4 x 4"):
        Simulator(kinect, context).AdvanceTo(0.01)


@pytest.mark.parametrize(
    "overlay, field",
    [
        ("kinect: {enabled: 1}", "'enabled'"),  # the schema's type check names the key
        ("kinect: {sigma_disparity: -0.1}", "kinect.sigma_disparity"),
        ("kinect: {min_depth_m: 5.0}", "kinect.min_depth_m"),
        ("kinect: {max_depth_m: 50}", "kinect.max_depth_m"),
        ("kinect: {latency_frames: 31}", "kinect.latency_frames"),
        ("kinect: {estimator_rate_hz: 100}", "kinect.estimator_rate_hz"),
        ("kinect: {X_WK: {xyz: [.nan, 0, 0]}}", "kinect.X_WK.xyz"),
        ("collision: {obstacles_from: eyes}", "collision.obstacles_from"),
        ("collision: {obstacles_from: kinect}", "collision.obstacles_from"),
        (
            "{kinect: {enabled: true}, collision: {obstacles_from: kinect, estimator: scene_graph}}",
            "collision.obstacles_from",
        ),
        ("{kinect: {enabled: true}, collision: {obstacles_from: kinect, render_at: operator}}", "collision.render_at"),
    ],
)
def test_scenario_refuses_bad_kinect_fields_by_name(overlay, field):
    """Each bad kinect field, and obstacles_from: kinect without what it needs, is one error naming the field."""
    with pytest.raises(ConfigurationError, match=field if field.startswith("'") else f"scenario field {field}:"):
        load_scenario(overlay=overlay)


def test_scenario_defaults_keep_todays_run():
    """Off by default, the scenario's boxes feed the estimator; obstacles_from: kinect renders on the robot side."""
    scenario = load_scenario()
    assert scenario.kinect.enabled is False and scenario.collision.obstacles_from == "scenario"
    assert scenario.collision.force_side() == "operator"
    kinect = load_scenario(overlay="{kinect: {enabled: true}, collision: {obstacles_from: kinect}}")
    assert kinect.collision.force_side() == "robot"
