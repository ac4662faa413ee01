# One distance reading of a ranger along its x-axis (the wrist IR range sensors publish it).
# Out of the sensor's range: +Inf (no return) or -Inf (nearer than min_range), REP 117.
std_msgs/Header header

uint8 ULTRASOUND=0
uint8 INFRARED=1

# Which radiation the ranger emits [enum above].
uint8 radiation_type
# Width of the arc the reading is valid in [rad], centred on the x-axis.
float32 field_of_view
# Nearest and farthest distance the ranger measures [m].
float32 min_range
float32 max_range
# The reading [m].
float32 range
