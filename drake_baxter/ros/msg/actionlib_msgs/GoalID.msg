# actionlib_msgs/GoalID (ROS 1 wire format): when a goal was requested, and its unique id.
time stamp
string id
