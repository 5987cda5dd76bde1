# Default parameters of the robochlam graph (ROS 2 params-file format).
# Override any of them with `robochlam run --params FILE` or `--ros-args -p name:=value`.
/robochlam/actuator:
  ros__parameters:
    amplitude_rad: 0.435            # a0 [rad]
    angular_frequency_rad_s: 1.31   # omega [rad/s]; calL = 2.20 for the paper tail
    phase_rad: 0.0
    publish_rate_hz: 100.0

/robochlam/monitor:
  ros__parameters:
    period_s: 1.0
