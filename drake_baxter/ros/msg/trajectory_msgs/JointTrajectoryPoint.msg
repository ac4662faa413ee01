# trajectory_msgs/JointTrajectoryPoint (ROS 1 wire format), in the order of JointTrajectory's joint_names.
float64[] positions
float64[] velocities
float64[] accelerations
float64[] effort
duration time_from_start
