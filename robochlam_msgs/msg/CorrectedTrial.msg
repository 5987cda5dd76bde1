# A finished strain-gauge trial with the thermal-drift correction applied: no-load readings at
# the start and end of the trial, the zero interpolated linearly in time between them.

std_msgs/Header header              # frame_id: swimmer_body; stamp: time of the end reading
uint32 trial                        # trial counter (as in StrainGauge.trial)
float64 start_time                  # s, mid-time of the start no-load window
float64 start_zero_voltage          # V
float64 end_time                    # s, mid-time of the end no-load window
float64 end_zero_voltage            # V
float64 noise_voltage               # V, mean no-load noise (one standard deviation)
float64 gain_n_per_v                # N/V, calibration gain used (force = gain (V - zero))
float64[] t                         # s, sample stamps
float64[] force                     # N, drift-corrected thrust along swimmer_body +x
float64[] uncertainty               # N, one standard deviation per sample
