# Strain-gauge calibration (docs/strain_gauge_calibration.md): F = gain (V - zero).
gain_n_per_v: 0.5
offset_v: 0.05
gain_stderr_n_per_v: 0.0
offset_stderr_v: 0.0
