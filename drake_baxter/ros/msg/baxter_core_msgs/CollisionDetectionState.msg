# Contact safety of one arm (topic /robot/limb/{side}/collision_detection_state): stopped by an impact.
std_msgs/Header header
bool collision_state
