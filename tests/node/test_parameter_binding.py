from dataclasses import dataclass, field

import pytest
from rclpy.node import Node
from rclpy.parameter import Parameter

from robochlam_nodes.ros.params import ParameterBinding, param
from robochlam_nodes.settings import SettingError


@dataclass(frozen=True, slots=True)
class Config:
    length_m: float = field(default=0.2, metadata=param("tail length [m]", 0.01, 2.0))
    points: int = field(default=65, metadata=param("grid points", 8, 4096))
    method: str = field(default="linear", metadata=param("model method"))
    gains: tuple[float, ...] = field(default=(1.0, 2.0), metadata=param("gains"))

    def __post_init__(self):
        if self.method not in ("linear", "nonlinear"):
            raise ValueError(f"method must be linear or nonlinear, got {self.method!r}")
        if self.points % 2 == 0:
            raise ValueError(f"points must be odd, got {self.points}")


@dataclass(frozen=True, slots=True)
class Device:
    """A device's settings: its fields are parameters, ``port`` under the name ``pump_port``."""

    port: str = field(default="", metadata=param("pump port", name="pump_port"))
    rate_hz: float = field(default=10.0, metadata=param("pump rate [Hz]", 0.0, 1000.0))

    def __post_init__(self):
        if self.port and not self.port.startswith("/dev/"):
            raise SettingError("port", f"must be a /dev path, got {self.port!r}")


@dataclass(frozen=True, slots=True)
class WithDevice:
    gain: float = field(default=1.0, metadata=param("gain"))
    device: Device = field(default_factory=Device)

    def __post_init__(self):
        if self.device.rate_hz > 100.0 * self.gain:
            raise ValueError(f"rate_hz must be <= 100 gain, got {self.device.rate_hz}")


def test_a_settings_group_is_declared_field_by_field_under_its_parameter_names(ros):
    node = ros.add(Node("binding", context=ros.context, parameter_overrides=[
        Parameter("pump_port", value="/dev/ttyUSB3")]))
    binding = ParameterBinding(node, WithDevice)
    assert binding.value == WithDevice(device=Device(port="/dev/ttyUSB3"))
    assert all(node.has_parameter(name) for name in ("gain", "pump_port", "rate_hz"))
    assert not node.has_parameter("port") and not node.has_parameter("device")
    assert node.describe_parameter("rate_hz").floating_point_range[0].to_value == 1000.0


def test_a_rejected_group_member_names_the_parameter_and_keeps_the_old_value(ros):
    node = ros.add(Node("binding", context=ros.context))
    seen = []
    binding = ParameterBinding(node, WithDevice, on_change=seen.append)
    result = node.set_parameters([Parameter("pump_port", value="COM3")])[0]
    assert not result.successful
    assert result.reason == "pump_port must be a /dev path, got 'COM3'"  # not "port ..."
    result = node.set_parameters([Parameter("rate_hz", value=500.0)])[0]
    assert not result.successful and "rate_hz must be <= 100 gain" in result.reason
    assert binding.value == WithDevice() and seen == []
    assert node.set_parameters([Parameter("gain", value=10.0)])[0].successful
    assert node.set_parameters_atomically([Parameter("rate_hz", value=500.0),
                                           Parameter("pump_port", value="/dev/pump")]).successful
    assert binding.value.device == Device(port="/dev/pump", rate_hz=500.0)
    assert binding.value.gain == 10.0 and len(seen) == 2


def test_a_bad_group_member_at_start_up_fails_the_node_naming_the_parameter(ros):
    node = ros.add(Node("binding", context=ros.context, parameter_overrides=[
        Parameter("pump_port", value="COM3")]))
    with pytest.raises(ValueError, match=r"^pump_port must be a /dev path"):
        ParameterBinding(node, WithDevice)


def test_binding_declares_parameters_with_descriptions_and_ranges(ros):
    node = ros.add(Node("binding", context=ros.context))
    binding = ParameterBinding(node, Config)
    assert binding.value == Config()
    descriptor = node.describe_parameter("length_m")
    assert descriptor.description == "tail length [m]"
    assert descriptor.floating_point_range[0].from_value == 0.01
    assert node.describe_parameter("points").integer_range[0].to_value == 4096


def test_dataclass_validation_rejects_and_keeps_old_value(ros):
    node = ros.add(Node("binding", context=ros.context))
    seen = []
    binding = ParameterBinding(node, Config, on_change=seen.append)
    result = node.set_parameters([Parameter("method", value="spectral")])[0]
    assert not result.successful
    assert "method must be linear or nonlinear" in result.reason
    assert binding.value.method == "linear" and node.get_parameter("method").value == "linear"
    assert seen == []


def test_accepted_change_replaces_the_config_and_calls_back(ros):
    node = ros.add(Node("binding", context=ros.context))
    seen = []
    binding = ParameterBinding(node, Config, on_change=seen.append)
    assert node.set_parameters([Parameter("points", value=129)])[0].successful
    assert binding.value.points == 129 and seen == [binding.value]
    assert node.set_parameters([Parameter("gains", value=[3.0, 4.0, 5.0])])[0].successful
    assert binding.value.gains == (3.0, 4.0, 5.0)


def test_invalid_startup_override_fails_the_node_with_the_reason(ros):
    node = ros.add(
        Node(
            "binding",
            context=ros.context,
            parameter_overrides=[Parameter("points", value=64)],
        )
    )
    with pytest.raises(ValueError, match="points must be odd"):
        ParameterBinding(node, Config)


def test_the_tail_parameters_have_one_home_and_one_value_for_all_nodes():
    import dataclasses

    import yaml

    from robochlam_nodes.nodes.actuator_node import ActuatorParams
    from robochlam_nodes.nodes.estimator_node import EstimatorParams
    from robochlam_nodes.nodes.model_node import ModelParams
    from robochlam_nodes.paths import config_file
    from robochlam_nodes.ros.params import TailParams

    tail = {f.name for f in dataclasses.fields(TailParams)}
    assert tail == {"length_m", "stiffness_n_m2", "xi_perp_pa_s"}
    for params in (ActuatorParams, ModelParams, EstimatorParams):
        assert issubclass(params, TailParams)
    data = yaml.safe_load(config_file("robochlam.yaml").read_text(encoding="utf-8"))
    assert data["/**"]["ros__parameters"] == dataclasses.asdict(TailParams())
    for key, entry in data.items():
        if key != "/**":
            assert not tail & set(entry["ros__parameters"]), key
