"""Rig backends (ROS-free): actuation, serial motor and ADC, strain gauge, camera, virtual rig.

Every class here is driven by explicit times from its caller (a node's timer) or owns a thread
with ``start()``/``stop()`` and a context manager; where a clock is needed (a fake device's,
a camera's timestamps, real-time pacing) it is a constructor argument.

* :mod:`.actuation`: base-angle generator with ramps, limits and Scotch-yoke kinematics.
* :mod:`.motor_serial`: motor-controller line protocol and pyserial client.
* :mod:`.adc_serial`: strain-gauge ADC line parsers and the reconnecting reader.
* :mod:`.gauge_records`: the records every gauge backend hands over (a leaf module).
* :mod:`.strain_gauge`: calibration, tare, thermal-drift correction, uncertainty.
* :mod:`.camera_source`: video-file and V4L2 frame sources, the camera backend table.
* :mod:`.gauge_source`: the strain gauge's sample-source protocol and backend table.
* :mod:`.drive`: the motor protocol and drive backend table.
* :mod:`.backends`: how a backend table entry is looked up and imported.
* :mod:`.render` and :mod:`.virtual`: the virtual rig (simulated tail, gauge and camera).
* :mod:`.config`: the rig configuration file (which backend serves each device).
* :mod:`.lineproto`: the framing shared by the serial protocols.

The fakes of these devices on pseudo-terminals (for tests, the virtual rig and demos) are in
:mod:`robochlam_nodes.devices`.
"""

from typing import TYPE_CHECKING

from robochlam_nodes.lazy import lazy_attributes

if TYPE_CHECKING:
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

#: Public name -> the submodule defining it, imported on first use (PEP 562): importing
#: one submodule, or this package, does not import the others.
_LAZY = {
    "ActuationConfig": "robochlam_nodes.rig.actuation",
    "ActuationGenerator": "robochlam_nodes.rig.actuation",
    "ActuationLimitError": "robochlam_nodes.rig.errors",
    "ActuationLimits": "robochlam_nodes.rig.actuation",
    "ActuationSample": "robochlam_nodes.rig.actuation",
    "ActuationState": "robochlam_nodes.rig.actuation",
    "CorrectedTrial": "robochlam_nodes.rig.strain_gauge",
    "DeviceError": "robochlam_nodes.rig.errors",
    "DeviceReplyError": "robochlam_nodes.rig.errors",
    "DeviceTimeoutError": "robochlam_nodes.rig.errors",
    "FrameSourceError": "robochlam_nodes.rig.errors",
    "GaugeCalibration": "robochlam_nodes.rig.strain_gauge",
    "GaugeCalibrationError": "robochlam_nodes.rig.errors",
    "GaugeReading": "robochlam_nodes.rig.strain_gauge",
    "NoLoadAccumulator": "robochlam_nodes.rig.strain_gauge",
    "NoLoadReading": "robochlam_nodes.rig.strain_gauge",
    "RigError": "robochlam_nodes.rig.errors",
    "ScotchYokeLever": "robochlam_nodes.rig.actuation",
    "StrainGaugeConverter": "robochlam_nodes.rig.strain_gauge",
    "TrialError": "robochlam_nodes.rig.errors",
    "correct_drift": "robochlam_nodes.rig.strain_gauge",
    "crank_radius_for_amplitude": "robochlam_nodes.rig.actuation",
    "fit_calibration": "robochlam_nodes.rig.strain_gauge",
    "load_gauge_calibration": "robochlam_nodes.rig.strain_gauge",
    "save_gauge_calibration": "robochlam_nodes.rig.strain_gauge",
    "tare": "robochlam_nodes.rig.strain_gauge",
    "yoke_harmonics": "robochlam_nodes.rig.actuation",
}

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


__getattr__, __dir__ = lazy_attributes(__name__, _LAZY, globals())
