# baxter_core_msgs/NavigatorState: one arm's (or the torso's) navigator, buttons, wheel and lights.
string[] button_names
bool[] buttons
uint8 wheel  # 0 .. 255, wrapping
string[] light_names  # the lights follow the button names
bool[] lights
