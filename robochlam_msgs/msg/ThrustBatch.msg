# Consecutive measured thrust samples in one message: the samples of thrust/measured (each
# WrenchStamped's stamp and force.x), published by the gauge at ~50 Hz for the graph's own
# consumers (comparator, estimator, monitor), which then take one message per batch instead of
# one per 1 kHz sample.

std_msgs/Header header              # frame_id: swimmer_body; stamp: the newest sample's stamp
float64[] t                         # s, sample stamps (ROS time), as in thrust/measured
float64[] force                     # N, thrust along swimmer_body +x, one per stamp
bool provisional                    # the newest sample's flag (as in StrainGauge.provisional)
uint32 trial                        # the newest sample's trial (as in StrainGauge.trial)
