# A rig with all three real devices (the worked example of the README, "Bring your own rig").
# Relative paths are relative to this file. Use stable port paths (/dev/serial/by-id/...).
actuator:
  backend: serial                     # the motor controller of docs/serial_protocols.md
  port: /dev/serial/by-id/usb-robochlam-motor-if00
  baudrate: 115200
  timeout_s: 0.5
  watchdog_s: 0.5                     # the controller stops the motor after 0.5 s of silence
  counts_per_rev: 4096
  crank_radius_m: 0.0093              # Scotch-yoke crank radius r: a0 = atan(r / l) = 0.435 rad
  lever_length_m: 0.02005             # lever pivot to follower line l
strain_gauge:
  backend: serial
  port: /dev/serial/by-id/usb-robochlam-adc-if00
  baudrate: 115200
  calibration_file: gauge_calibration.yaml
camera:
  backend: file                       # v4l2 for a live camera (source: /dev/video0)
  source: tail.avi
  loop: true
  realtime: true
  fps: 30
  mono: true
  calibration_file: tail_calibration.yaml
  camera_info_file: camera_info.yaml
