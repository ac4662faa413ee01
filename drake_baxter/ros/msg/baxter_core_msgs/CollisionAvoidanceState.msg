# Self-collision avoidance of one arm (topic /robot/limb/{side}/collision_avoidance_state).
std_msgs/Header header
bool other_arm
string[] collision_object
