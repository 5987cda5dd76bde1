# Camera calibration as ROS camera_calibration writes it (ost.yaml): a 720x480 camera 0.5 m
# above the tank, without distortion (f = 0.5 m / 0.000416667 m/px = 1200 px).
image_width: 720
image_height: 480
camera_name: tank_camera
camera_matrix:
  rows: 3
  cols: 3
  data: [1200.0, 0.0, 359.5, 0.0, 1200.0, 239.5, 0.0, 0.0, 1.0]
distortion_model: plumb_bob
distortion_coefficients:
  rows: 1
  cols: 5
  data: [0.0, 0.0, 0.0, 0.0, 0.0]
rectification_matrix:
  rows: 3
  cols: 3
  data: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
projection_matrix:
  rows: 3
  cols: 4
  data: [1200.0, 0.0, 359.5, 0.0, 0.0, 1200.0, 239.5, 0.0, 0.0, 0.0, 1.0, 0.0]
