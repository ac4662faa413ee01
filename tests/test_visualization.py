"""The Meshcat view: the scene, each arm's target triad and force arrow are published while simulating."""

from pydrake.geometry import Meshcat
from pydrake.systems.analysis import Simulator

from drake_baxter.scenario import load_scenario, with_overrides
from drake_baxter.stations.teleop import build_teleop_diagram


def test_overlay_publishes_target_and_force():
    """After a short run the overlay has set each arm's target transform and force line in Meshcat."""
    meshcat = Meshcat()  # a free local port; nothing connects to it
    scenario = with_overrides(load_scenario(), duration_s=0.2)
    handles = build_teleop_diagram(scenario, log=False, meshcat=meshcat)
    simulator = Simulator(handles.diagram)
    handles.set_initial_state(simulator.get_mutable_context())
    simulator.AdvanceTo(0.2)
    for side in ("right", "left"):
        assert meshcat.HasPath(f"/teleop/{side}/target")
        assert meshcat.HasPath(f"/teleop/{side}/force")
    assert meshcat.HasPath("/drake/visual")
    assert handles.diagram.HasSubsystemNamed("meshcat_overlay")


def test_kinect_overlay_draws_the_estimated_boxes_and_deletes_old_ones():
    """The Kinect overlay draws each box on its input under /kinect/boxes and removes a box no longer given."""
    from pydrake.common.value import AbstractValue

    from drake_baxter.numerics.collision import OrientedBox
    from drake_baxter.stations.visualization import KinectBoxesOverlay

    meshcat = Meshcat()
    overlay = KinectBoxesOverlay(meshcat)
    context = overlay.CreateDefaultContext()
    boxes = tuple(
        OrientedBox.from_xyz_rpy(f"kinect_{i}", [0.8, 0.1 * i, 0.0], [0, 0, 0.2], [0.05, 0.05, 0.1]) for i in range(2)
    )
    overlay.GetInputPort("boxes").FixValue(context, AbstractValue.Make(boxes))
    overlay.ForcedPublish(context)
    assert meshcat.HasPath("/kinect/boxes/kinect_0") and meshcat.HasPath("/kinect/boxes/kinect_1")
    overlay.GetInputPort("boxes").FixValue(context, AbstractValue.Make(boxes[1:]))
    overlay.ForcedPublish(context)
    assert not meshcat.HasPath("/kinect/boxes/kinect_0") and meshcat.HasPath("/kinect/boxes/kinect_1")
