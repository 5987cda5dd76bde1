# Tail centreline sampled along arc length, in tail_base.

std_msgs/Header header              # frame_id: tail_base
string source                       # "camera", "linear", "linear-fd", "nonlinear", ...
float64 length                      # m, tail length
bool valid                          # false: shape unusable, reason says why
float64 confidence                  # 1, in [0, 1]
string reason                       # empty when valid
float64[] s                         # m, arc length from the base
float64[] x                         # m, tail_base x (along the undeflected tail)
float64[] y                         # m, tail_base y (lateral)
