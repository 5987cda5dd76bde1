"""docs/ARCHITECTURE.md's "to add X" rows, each done once from a test (no project module edited)."""

import argparse
import dataclasses
import sys
import types

import pytest

from robochlam_nodes.cli import main as cli
from robochlam_nodes.ehd import methods
from robochlam_nodes.ehd.errors import ModelError
from robochlam_nodes.ehd.scene import paper_scene
from robochlam_nodes.ros import topics


def test_a_model_method_is_one_registry_entry(monkeypatch):
    """A method with an estimate is callable by name and picked by auto when it is cheapest."""
    base = methods.entry("linear")

    def toy(scene, on_step=None, **options):
        pred = base(scene)
        return dataclasses.replace(pred, method="toy", message="toy: the linear theory")

    def estimate(scene, tolerance):
        return methods.Candidate({}, 0.0, 0.0)  # exact and free: auto must take it

    monkeypatch.setitem(methods.METHODS, "toy", methods.Method(toy, estimate=estimate))
    scene = paper_scene(1.31, 0.435)
    assert "toy" in methods.method_names()
    assert methods.predict(scene, method="toy").method == "toy"
    chosen = methods.predict(scene)
    assert chosen.method == "toy" and chosen.message.startswith("auto: toy")


def test_every_method_choice_comes_from_the_registry(monkeypatch):
    """The CLI's --method, the sweep plan and the nodes' method parameters take a new entry."""
    from robochlam_nodes.cli import analyze, sweep
    from robochlam_nodes.nodes.estimator_node import EstimatorParams
    from robochlam_nodes.nodes.model_node import ModelParams
    from robochlam_nodes.sweep.plan import SweepSettings

    monkeypatch.setitem(methods.METHODS, "toy", methods.entry("linear"))
    for command in (analyze, sweep):
        parser = argparse.ArgumentParser()
        command.add_arguments(parser)
        (action,) = [a for a in parser._actions if a.dest == "method"]
        assert list(action.choices) == methods.method_names(), command.__name__
    assert ModelParams(method="toy").method == "toy"
    assert EstimatorParams(method="toy").method == "toy"
    assert SweepSettings(method="toy").method == "toy"
    for params in (ModelParams, EstimatorParams, SweepSettings):
        with pytest.raises(ValueError, match="toy"):  # the error lists the registry
            params(method="no such method")


def test_every_endpoint_of_the_nodes_takes_its_name_from_the_topic_table():
    """No publisher, subscription, service or client in nodes/ names its topic in a literal."""
    import ast
    from pathlib import Path

    import robochlam_nodes.nodes as nodes_package

    endpoints = {"create_publisher", "create_subscription", "create_service", "create_client",
                 "subscribe", "BlockingService", "queued"}
    literal = []
    for path in sorted(Path(nodes_package.__file__).parent.glob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if not isinstance(node, ast.Call):
                continue
            func = node.func
            name = func.attr if isinstance(func, ast.Attribute) else getattr(func, "id", "")
            if name not in endpoints:
                continue
            for arg in node.args:
                if isinstance(arg, ast.Constant) and "/" in str(arg.value):
                    literal.append(f"{path.name}:{node.lineno}: {arg.value}")
    assert literal == []


def test_a_topic_is_one_table_entry(monkeypatch):
    toy = topics.Topic("toy/stream", "std_msgs/msg/Float64", "STATE")
    monkeypatch.setitem(topics.TOPICS, toy.name, toy)
    assert topics.TOPICS["toy/stream"].full_name("/rigA") == "/rigA/toy/stream"
    assert toy.msg_type().__name__ == "Float64"
    from robochlam_nodes.ros import qos

    assert toy.qos() is qos.STATE


def test_a_cli_command_is_one_module_and_one_table_entry(monkeypatch, capsys):
    module = types.ModuleType("robochlam_nodes.cli.toy")
    module.__doc__ = "A toy command."

    def add_arguments(parser: argparse.ArgumentParser) -> None:
        parser.add_argument("--times", type=int, default=1)

    def run(args: argparse.Namespace) -> int:
        print("toy " * args.times)
        return 0

    module.add_arguments = add_arguments
    module.run = run
    monkeypatch.setitem(sys.modules, "robochlam_nodes.cli.toy", module)
    monkeypatch.setitem(cli.COMMANDS, "toy", "a toy command")
    assert cli.main(["toy", "--times", "2"]) == 0
    assert capsys.readouterr().out.strip() == "toy toy"


def test_an_unknown_method_names_the_registered_ones():
    with pytest.raises(ModelError, match="registered methods are: auto, linear"):
        methods.predict(paper_scene(1.31, 0.435), method="toy")


class CsvVolts:
    """A toy ADC line format, ``<t_us>,<volts>``: no sequence numbers, so lines are counted."""

    max_line_bytes = 40

    def __init__(self) -> None:
        self.lines = 0

    def parse_line(self, line: bytes):
        from robochlam_nodes.rig.gauge_records import AdcSample
        from robochlam_nodes.rig.lineproto import FrameError

        try:
            t_us, volts = line.decode("ascii").split(",")
            sample = AdcSample(self.lines, int(t_us), float(volts))
        except (UnicodeDecodeError, ValueError):
            raise FrameError(f"expected t_us,volts, got {line!r}") from None
        self.lines += 1
        return sample


def test_an_adc_line_protocol_is_one_parser_class_and_one_table_entry(monkeypatch, tmp_path):
    """The real reconnecting reader reads the toy format over a pty, across an unplug."""
    from robochlam_nodes.devices.adc import PtyAdcDevice
    from robochlam_nodes.rig import gauge_source
    from robochlam_nodes.rig.gauge_records import AdcSample, LinkState

    monkeypatch.setitem(gauge_source.GAUGES, "csv", f"{__name__}:CsvVolts")
    link = tmp_path / "adc"
    reader = gauge_source.open_gauge(gauge_source.GaugeSettings(backend="csv", port=str(link)))
    with PtyAdcDevice(link) as device, reader:
        assert reader.wait_for(lambda st: st.state is LinkState.CONNECTED, 5.0)
        device.emit_raw(b"1000,0.25\n2000,-0.5\nnot,a,sample\n")
        assert reader.wait_for(lambda st: st.stats.samples == 2, 5.0)
        device.disconnect()
        assert reader.wait_for(lambda st: st.state is LinkState.RECONNECTING, 5.0)
        device.connect()
        assert reader.wait_for(lambda st: st.state is LinkState.CONNECTED, 5.0)
        device.emit_raw(b"3000,1.5\n")
        assert reader.wait_for(lambda st: st.stats.samples == 3, 5.0)
        got = reader.drain()
        status = reader.status()
    assert got == [AdcSample(0, 1000, 0.25), AdcSample(1, 2000, -0.5), AdcSample(2, 3000, 1.5)]
    assert status.stats.garbage_lines == 1 and status.reconnects == 1
