# Default parameters of the robochlam graph (ROS 2 params-file format).
# Override any of them with `robochlam run --params FILE` or `--ros-args -p name:=value` (or
# `--ros-args --params-file FILE`): those win over this file's entries, its node entries too.
# The tail and fluid (ros/params.py TailParams), set once for every node that declares them
# (actuator, model, estimator, virtual rig): the paper's 20 cm tail (ehd/scene.py paper_scene).
/**:
  ros__parameters:
    length_m: 0.2                   # tail length L [m]
    stiffness_n_m2: 6.1e-4          # bending stiffness A [N m^2]
    xi_perp_pa_s: 6.82              # normal drag coefficient [Pa s]

/robochlam/actuator:
  ros__parameters:
    amplitude_rad: 0.435            # a0 [rad]
    angular_frequency_rad_s: 1.31   # omega [rad/s]; calL = 2.20 for the paper tail
    phase_rad: 0.0
    publish_rate_hz: 100.0

/robochlam/monitor:
  ros__parameters:
    period_s: 1.0
