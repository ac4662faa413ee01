# An uncompressed image, row by row from the top-left pixel. The stamp is when it was taken; frame_id is
# the camera's optical frame (x right, y down in the image, z along the view).
std_msgs/Header header

uint32 height         # rows
uint32 width          # columns
string encoding       # the pixel layout: channels, their order and size (e.g. bgra8, rgb8, mono8)
uint8 is_bigendian    # byte order of multi-byte channels
uint32 step           # bytes per row (at least width times the pixel's bytes)
uint8[] data          # step * height bytes
