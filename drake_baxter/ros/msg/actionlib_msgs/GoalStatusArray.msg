# actionlib_msgs/GoalStatusArray (ROS 1 wire format): the goals an action server tracks.
Header header
GoalStatus[] status_list
