# Tail calibration (docs/formats.md): image scale, the base's pixel, the undeflected tail's direction.
meters_per_pixel: 0.0004166666666666667   # 0.2 m over 480 px
base_pixel: [150.0, 240.0]                 # px (u right, v down)
rest_direction_deg: 0.0                    # the undeflected tail points along +u
tail_length_m: 0.2
