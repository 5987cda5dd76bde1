"""Rig backends (ROS-free): actuation, serial motor and ADC, strain gauge, camera, virtual rig.

Every class here is driven by explicit times from its caller (a node's timer) or owns a thread
with ``start()``/``stop()`` and a context manager; where a clock is needed (a fake device's,
a camera's timestamps, real-time pacing) it is a constructor argument.

* :mod:`.actuation`: base-angle generator with ramps, limits and Scotch-yoke kinematics.
* :mod:`.motor_serial`: motor-controller line protocol, pyserial client, pty fake.
* :mod:`.adc_serial`: strain-gauge ADC stream parser, reconnecting reader, pty fake.
* :mod:`.strain_gauge`: calibration, tare, thermal-drift correction, uncertainty.
* :mod:`.camera_source`: video-file and V4L2 frame sources.
* :mod:`.render` and :mod:`.virtual`: the virtual rig (simulated tail, gauge and camera).
* :mod:`.config`: the rig configuration file (which backend serves each device).
* :mod:`.lineproto`: the framing shared by the serial protocols.
"""

from robochlam_nodes.rig.actuation import (
    ActuationConfig,
    ActuationGenerator,
    ActuationLimits,
    ActuationSample,
    ActuationState,
    ScotchYokeLever,
    crank_radius_for_amplitude,
    yoke_harmonics,
)
from robochlam_nodes.rig.errors import (
    ActuationLimitError,
    DeviceError,
    DeviceReplyError,
    DeviceTimeoutError,
    FrameSourceError,
    GaugeCalibrationError,
    RigError,
    TrialError,
)
from robochlam_nodes.rig.strain_gauge import (
    CorrectedTrial,
    GaugeCalibration,
    GaugeReading,
    NoLoadAccumulator,
    NoLoadReading,
    StrainGaugeConverter,
    correct_drift,
    fit_calibration,
    load_gauge_calibration,
    save_gauge_calibration,
    tare,
)

__all__ = [
    "ActuationConfig",
    "ActuationGenerator",
    "ActuationLimitError",
    "ActuationLimits",
    "ActuationSample",
    "ActuationState",
    "CorrectedTrial",
    "DeviceError",
    "DeviceReplyError",
    "DeviceTimeoutError",
    "FrameSourceError",
    "GaugeCalibration",
    "GaugeCalibrationError",
    "GaugeReading",
    "NoLoadAccumulator",
    "NoLoadReading",
    "RigError",
    "ScotchYokeLever",
    "StrainGaugeConverter",
    "TrialError",
    "correct_drift",
    "crank_radius_for_amplitude",
    "fit_calibration",
    "load_gauge_calibration",
    "save_gauge_calibration",
    "tare",
    "yoke_harmonics",
]
