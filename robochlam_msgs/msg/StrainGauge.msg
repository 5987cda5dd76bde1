# One strain-gauge sample converted to propulsive force.

std_msgs/Header header              # frame_id: swimmer_body
float64 voltage                     # V, raw bridge voltage
float64 zero_voltage                # V, no-load voltage at the start of the trial
float64 drift                       # V, drift estimate at this sample (0 while provisional)
float64 force                       # N, thrust along swimmer_body +x
float64 uncertainty                 # N, one standard deviation from the no-load noise
bool provisional                    # true until the end-of-trial zero is known
uint32 trial                        # trial counter (increments at each start tare)
