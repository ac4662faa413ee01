"""ObjectPoseEstimator: the Kinect's point cloud to tracked boxes on the table (thesis 5.2.4 and its [31]).

A thin wrapper of :mod:`drake_baxter.perception.object_pose`: at its rate it reads the point cloud (in
the world frame, from Drake's DepthImageToPointCloud), poses the robot's own collision geometry at the
measured joint angles (a private copy of the robot model: :class:`RobotShapes`), runs
:func:`~drake_baxter.perception.object_pose.estimate_boxes` and
:func:`~drake_baxter.perception.object_pose.update_tracks`, and offers the tracked boxes.
"""

from __future__ import annotations

from pydrake.common.value import AbstractValue
from pydrake.geometry import Box, Cylinder, SceneGraph, Sphere
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import BodyIndex
from pydrake.perception import PointCloud
from pydrake.systems.framework import LeafSystem

from drake_baxter.errors import ConfigurationError
from drake_baxter.numerics.collision import OrientedBox
from drake_baxter.perception.object_pose import (
    EstimatedBox,
    EstimatorSettings,
    Primitive,
    TrackerState,
    estimate_frame,
    initial_state,
)
from drake_baxter.robot import baxter_spec as spec
from drake_baxter.robot.model import READY_POSE, add_baxter
from drake_baxter.validation import finite_vector, positive_finite, whole_number

__all__ = ["ObjectPoseEstimator", "RobotShapes", "frame_boxes", "tracked_boxes"]


class RobotShapes:
    """Baxter's collision geometry (boxes and cylinders, grippers open) posed at given arm angles, from a
    private plant of the robot model (so the estimator needs only the measured joint angles)."""

    def __init__(self):
        self._plant = MultibodyPlant(0.0)
        scene_graph = SceneGraph()
        self._plant.RegisterAsSourceForSceneGraph(scene_graph)
        self._instances = add_baxter(self._plant, grippers=True)
        self._plant.Finalize()
        self._context = self._plant.CreateDefaultContext()
        inspector = scene_graph.model_inspector()
        self._shapes = []  # (body, X_BG, kind, size)
        for index in range(self._plant.num_bodies()):
            body = self._plant.get_body(BodyIndex(index))
            for geometry in self._plant.GetCollisionGeometriesForBody(body):
                shape = inspector.GetShape(geometry)
                X_BG = inspector.GetPoseInFrame(geometry)
                if isinstance(shape, Box):
                    self._shapes.append((body, X_BG, "box", tuple(0.5 * shape.size())))
                elif isinstance(shape, Cylinder):
                    self._shapes.append((body, X_BG, "cylinder", (shape.radius(), 0.5 * shape.length())))
                elif isinstance(shape, Sphere):
                    self._shapes.append((body, X_BG, "sphere", (shape.radius(),)))
        self.set_arms({side: READY_POSE[side] for side in spec.SIDES})

    def set_arms(self, q: dict) -> None:
        """Poses the arms at ``q`` (side -> 7 angles [rad]); non-finite angles are refused."""
        for side, angles in q.items():
            self._plant.SetPositions(
                self._context,
                self._instances.arms[side],
                finite_vector(angles, f"RobotShapes {side} joint angles", size=7),
            )

    def primitives(self) -> list[Primitive]:
        """The shapes posed in W at the last :meth:`set_arms`."""
        return [
            Primitive(kind, (self._plant.EvalBodyPoseInWorld(self._context, body) @ X_BG).GetAsMatrix4(), size)
            for body, X_BG, kind, size in self._shapes
        ]


def _oriented(name: str, box: EstimatedBox) -> OrientedBox:
    return OrientedBox(name, RigidTransform(RotationMatrix(box.R_WB), box.p_WBo_W), box.half_extents)


def tracked_boxes(
    state: TrackerState, plane: EstimatedBox | None = None, further: TrackerState | None = None
) -> tuple[OrientedBox, ...]:
    """The tracks as collision-feedback boxes, named ``kinect_<identity>`` (a hidden one, kept unseen behind
    the robot, is none), after the dominant plane's box ``kinect_plane`` (if given) and the further planes'
    tracked boxes ``kinect_plane_<identity>`` (if given)."""
    head = (_oriented("kinect_plane", plane),) if plane is not None else ()
    if further is not None:
        head += tuple(_oriented(f"kinect_plane_{track.identity}", track.box) for track in further.tracks)
    return head + tuple(_oriented(f"kinect_{track.identity}", track.box) for track in state.tracks if not track.hidden)


def frame_boxes(state: tuple) -> tuple[OrientedBox, ...]:
    """The boxes of an :func:`~drake_baxter.perception.object_pose.estimate_frame` state: every plane's
    and every track's (:func:`tracked_boxes`)."""
    tracker, _, plane, further = state
    return tracked_boxes(tracker, plane, further)


class ObjectPoseEstimator(LeafSystem):
    """Boxes on the plane the point cloud shows, the robot's own points removed, tracked across frames.

    .. pydrake_system::

        name: ObjectPoseEstimator
        input_ports:
        - point_cloud
        - right.q
        - left.q
        output_ports:
        - boxes

    Ports:
        point_cloud: a PointCloud in the world frame [m] (NaN where there is no return).
        right.q, left.q (7 each): the measured joint angles [rad] (unconnected: the ready pose).
        boxes: a tuple of OrientedBox: the dominant supporting plane's (``kinect_plane``, the last one
            seen), the further planes' tracked ones (``kinect_plane_<identity>``: a shelf's top, a
            compartment's floor) and the tracks after the last frame (``kinect_<identity>``).

    Args:
        settings: the estimator's parameters (default: EstimatorSettings()).
        rate_hz: frames per second, in (0, 100].
        seed: RANSAC's random draws' seed (with the frame number).
        robot: the robot's shapes (default: Baxter's model); None: no robot removal.
    """

    def __init__(
        self,
        settings: EstimatorSettings | None = None,
        *,
        rate_hz: float = 10.0,
        seed: int = 0,
        robot: RobotShapes | None | str = "baxter",
    ):
        super().__init__()
        settings = EstimatorSettings() if settings is None else settings
        if not isinstance(settings, EstimatorSettings):
            raise ConfigurationError(
                f"ObjectPoseEstimator settings must be EstimatorSettings, got {type(settings).__name__}"
            )
        positive_finite(rate_hz, "ObjectPoseEstimator rate_hz", maximum=100.0)
        self._seed = whole_number(seed, "ObjectPoseEstimator seed", minimum=0, maximum=2**63 - 1)
        self._settings = settings
        self._robot = RobotShapes() if robot == "baxter" else robot
        self._cloud = self.DeclareAbstractInputPort("point_cloud", AbstractValue.Make(PointCloud()))
        self._arms = {side: self.DeclareVectorInputPort(f"{side}.q", 7) for side in spec.SIDES}
        # The tracker, the number of frames taken, the last dominant plane's box (None before one is seen)
        # and the further planes' tracker (estimate_frame's state).
        self._tracker = self.DeclareAbstractState(AbstractValue.Make(initial_state()))
        self.DeclarePeriodicUnrestrictedUpdateEvent(1.0 / rate_hz, 0.0, self._take_frame)
        self._boxes = self.DeclareAbstractOutputPort(
            "boxes",
            lambda: AbstractValue.Make(()),
            self._calc_boxes,
            prerequisites_of_calc={self.abstract_state_ticket(self._tracker)},
        )

    def tracker(self, context) -> TrackerState:
        """The tracks in ``context``."""
        return context.get_abstract_state(self._tracker).get_value()[0]

    def _take_frame(self, context, state) -> None:
        robot = []
        if self._robot is not None:
            self._robot.set_arms(
                {side: port.Eval(context) for side, port in self._arms.items() if port.HasValue(context)}
            )
            robot = self._robot.primitives()
        cloud = self._cloud.Eval(context)
        state.get_mutable_abstract_state(self._tracker).set_value(
            estimate_frame(
                context.get_abstract_state(self._tracker).get_value(), cloud.xyzs(), self._settings, self._seed, robot
            )[0]
        )

    def _calc_boxes(self, context, output) -> None:
        output.set_value(frame_boxes(context.get_abstract_state(self._tracker).get_value()))
