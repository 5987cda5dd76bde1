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
