# The example rig with a Dynamixel servo turning the tail base instead of the motor controller
# and its Scotch yoke (docs/servo_dynamixel.md). Same gauge and camera as rig.yaml.
actuator:
  backend: dynamixel                  # X series, Protocol 2.0, position control
  port: /dev/serial/by-id/usb-FTDI_USB__-__Serial_Converter_FT4NNZ55-if00-port0
  baudrate: 1000000                   # Baud Rate (8) set to 3 once (57600 as shipped: too slow at 100 Hz)
  timeout_s: 0.5                      # least reply timeout (the SDK alone waits ~34 ms + line)
  watchdog_s: 0.5                     # link check only: the servo has no watchdog
  motor_id: 1
  counts_per_rev: 4096
  zero_position: 2048                 # Present Position at psi = 0 (the horn's middle mark)
  direction: -1                       # horn facing down into the tank
  min_angle_rad: -1.0                 # written to the servo's Min/Max Position Limit
  max_angle_rad: 1.0
  profile_velocity_rad_s: 4.0         # > a0 omega of every actuation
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
