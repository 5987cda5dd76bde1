# Model prediction of the propulsive force for the current actuation.

std_msgs/Header header              # frame_id: swimmer_body; stamp of the actuation used
string method                       # "linear", "linear-fd", "nonlinear"
float64 instantaneous_force         # N, thrust along swimmer_body +x at this phase
float64 mean_force                  # N, period-mean thrust
float64 dimensionless_length        # 1, calL = L (omega xi_perp / A)^(1/4)
float64 dimensionless_force         # 1, calF = <F> / (a0^2 l_w^2 (xi_perp - xi_par) omega)
float64 amplitude                   # rad, a0 used
float64 angular_frequency           # rad/s, omega used
float64 phase                       # rad, actuation phase used
float64 compute_time                # s, wall time of the computation
float64 error_estimate              # 1, estimated relative error of mean_force
bool converged                      # false: the method failed and a fallback was used
string message                      # solver status or fallback reason
