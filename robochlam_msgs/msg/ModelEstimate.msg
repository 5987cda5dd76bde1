# Live fit of the tail's bending stiffness and the fluid's drag over a sliding window
# (the estimator node; the same fit as `robochlam fit`). Uncertainties: one standard deviation.

std_msgs/Header header              # stamp: end of the window; frame_id: tail_base
float64 stiffness                   # N m^2, bending stiffness A
float64 stiffness_uncertainty       # N m^2
float64 xi_perp                     # Pa s, normal drag coefficient per unit length
float64 xi_perp_uncertainty         # Pa s
float64 xi_par                      # Pa s, tangential drag (nominal ratio to xi_perp)
float64 gauge_offset                # N, fitted constant gauge offset (0: not fitted)
float64 gauge_offset_uncertainty    # N
float64 window_start                # s (stamp time), start of the first settled cycle used
float64 window_end                  # s (stamp time), end of the last settled cycle used
uint32 conditions                   # steady conditions in the window
float64 reduced_chi2                # 1, chi^2 / degrees of freedom of the fit
float64 stiffness_deviation         # 1, stiffness / nominal - 1
float64 xi_perp_deviation           # 1, xi_perp / nominal - 1
bool in_band                        # false: the estimate left the nominal scene's band
string method                       # model method of the fit
