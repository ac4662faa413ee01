# trajectory_msgs/JointTrajectory (ROS 1 wire format).
Header header
string[] joint_names
JointTrajectoryPoint[] points
