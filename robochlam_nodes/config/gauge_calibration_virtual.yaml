# Strain-gauge calibration of the virtual rig (cantilever + amplifier 2.0 V/N, 0.05 V at no load).
# A real rig's file comes from the calibration procedure in docs/strain_gauge_calibration.md.
gain_n_per_v: 0.5
offset_v: 0.05
gain_stderr_n_per_v: 0.0
offset_stderr_v: 0.0
# The gauge's stated thermal drift of its zero (1 sigma): the virtual rig drifts 2e-6 V/s
# (virtual_rig drift_rate_v_per_s), i.e. 1e-6 N/s; provisional samples carry it.
drift_spec_v_per_s: 2.0e-6
