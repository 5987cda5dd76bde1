# The mapping between camera pixels and the tail_base frame (the tail calibration file,
# docs/formats.md). Published latched (transient local) on camera/tail_calibration.
# Pixel coordinates (u, v): u to the right, v growing downwards. The undeflected tail points
# along (cos d, -sin d) in pixels (d = rest_direction_deg); tail_base +y is +x turned 90 degrees
# counter-clockwise as seen on screen.
std_msgs/Header header          # frame_id: the camera frame of the images
float64 meters_per_pixel        # m/px, image scale in the plane of the tail
float64 base_pixel_u            # px, column of the tail base
float64 base_pixel_v            # px, row of the tail base
float64 rest_direction_deg      # deg, direction of the undeflected tail on screen (0 = +u, 90 = up)
float64 tail_length_m           # m, tail length L
