# Commanded base actuation of the tail: psi(0, t) = amplitude * sin(phase),
# phase = integral of angular_frequency dt + phase offset (continuous, no jumps).

uint8 STATE_IDLE=0
uint8 STATE_RAMPING=1
uint8 STATE_RUNNING=2
uint8 STATE_STOPPING=3

std_msgs/Header header              # frame_id: tail_base
float64 amplitude                   # rad, target base-angle amplitude a0
float64 effective_amplitude         # rad, amplitude applied now (ramp included)
float64 angular_frequency           # rad/s, omega
float64 phase                       # rad, current actuation phase, wrapped to [0, 2 pi)
float64 base_angle                  # rad, psi(0, t) actually applied
float64 base_angular_rate           # rad/s, d psi(0, t) / dt
uint8 state                         # one of STATE_*
uint32 cycle                        # whole periods completed since the last start
float64[] harmonic_amplitudes       # rad, |psi_k| of the base angle at k * omega, k = 1..n
