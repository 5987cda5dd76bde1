# Measurement minus prediction, instantaneous and over whole settled actuation cycles.

std_msgs/Header header              # frame_id: swimmer_body
float64 measured_force              # N, instantaneous measured thrust
float64 predicted_force             # N, instantaneous predicted thrust (aligned by stamp)
float64 residual_force              # N, measured - predicted
float64 measured_mean_force         # N, mean over the settled whole cycles
float64 measured_mean_force_uncertainty  # N, one standard deviation
float64 predicted_mean_force        # N, mean over the same cycles
float64 residual_mean_force         # N, measured - predicted mean
float64 relative_mean_residual      # 1, residual_mean_force / |predicted_mean_force|
bool shapes_valid                   # false: no measured/predicted shape pair yet (shapes are 0)
float64 shape_difference            # 1, last frame: ||y_meas - y_pred||_2 / (L N) (paper Fig. 5)
float64 mean_shape_difference       # 1, time average of shape_difference
uint32 cycles                       # whole cycles in the means
bool settled                        # false while transients are excluded
