# A window of an image [pixels]; all zero (or the full image) means the whole image.
uint32 x_offset       # the window's leftmost column
uint32 y_offset       # the window's top row
uint32 height
uint32 width
bool do_rectify       # true: the window is in the rectified image
