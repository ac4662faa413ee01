"""``/clock`` from fake-baxter's simulation, for ROS clients that run on simulated time (``/use_sim_time``).

ROS 1's simulators (Gazebo, and Baxter's own baxter_simulator on it) publish the simulation's time on
``/clock`` (rosgraph_msgs/Clock); a node started while the master's ``/use_sim_time`` parameter is
true takes ``rospy.get_time()``, its ``Rate``, ``sleep`` and timeouts from it. fake-baxter does the
same when ``/use_sim_time`` is true as it starts (set it before: ``rosparam set /use_sim_time true``):
then an SDK program's waits (``wait_for_result(15 s)``, ``move_to_joint_positions(timeout=15)``) are
in simulated seconds, and hold on a machine too busy for fake-baxter to keep real time. Otherwise it
publishes nothing here and everyone runs on the wall clock. The rate is ours.
"""

from __future__ import annotations

from pydrake.systems.framework import EventStatus, LeafSystem

from drake_baxter.validation import positive_finite

__all__ = ["CLOCK_RATE_HZ", "CLOCK_TOPIC", "USE_SIM_TIME_PARAM", "ClockPublisher", "add_sim_clock"]

CLOCK_TOPIC, USE_SIM_TIME_PARAM = "/clock", "/use_sim_time"
#: /clock's rate (ours; Gazebo's default is 1 kHz) [Hz]: the resolution of the clients' time.
CLOCK_RATE_HZ = 200.0


class ClockPublisher(LeafSystem):
    """The simulation's time at ``rate_hz`` (from one period on: ROS reads time 0 as "no time yet");
    ``publish(t)`` sends it [s]."""

    def __init__(self, publish, *, rate_hz: float = CLOCK_RATE_HZ):
        super().__init__()
        self._publish = publish
        period = 1.0 / positive_finite(rate_hz, "rate_hz")
        self.DeclarePeriodicPublishEvent(period, period, self._send)

    def _send(self, context):
        self._publish(context.get_time())
        return EventStatus.Succeeded()


def add_sim_clock(builder, rospy) -> bool:
    """Adds a ClockPublisher (named ``sim_clock``) on ``/clock`` when the master's /use_sim_time is
    true; returns whether it did."""
    if rospy.get_param(USE_SIM_TIME_PARAM, False) is not True:
        return False
    from rosgraph_msgs.msg import Clock

    publisher = rospy.Publisher(CLOCK_TOPIC, Clock, queue_size=10, tcp_nodelay=True)
    builder.AddNamedSystem(
        "sim_clock", ClockPublisher(lambda t: publisher.publish(Clock(clock=rospy.Time.from_sec(t))))
    )
    return True
