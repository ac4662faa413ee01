# A pinhole camera's calibration, sent beside each of its images (same header).
std_msgs/Header header

uint32 height                 # the image's rows
uint32 width                  # the image's columns
string distortion_model       # e.g. plumb_bob
float64[] D                   # the distortion model's parameters
float64[9] K                  # intrinsics [fx 0 cx; 0 fy cy; 0 0 1], row-major [pixels]
float64[9] R                  # rectification rotation, row-major
float64[12] P                 # projection [fx' 0 cx' Tx; 0 fy' cy' Ty; 0 0 1 0], row-major

uint32 binning_x              # pixels combined horizontally (0 or 1: none)
uint32 binning_y              # and vertically
RegionOfInterest roi          # the part of the full image sent
