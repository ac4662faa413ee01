# control_msgs/JointTolerance (ROS 1 wire format): 0 leaves the server's default, -1 erases it.
string name
float64 position  # [rad]
float64 velocity  # [rad/s]
float64 acceleration  # [rad/s^2]
