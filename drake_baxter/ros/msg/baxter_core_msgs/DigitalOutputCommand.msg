# baxter_core_msgs/DigitalOutputCommand: set a digital output by name.
string name
bool value
