import argparse

import pytest

from robochlam_nodes.cli import run as run_cli


def _args(*argv: str) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    run_cli.add_arguments(parser)
    return parser.parse_args(list(argv))


def _names(modules: list[str]) -> list[str]:
    inverse = {m: n for n, m in run_cli.NODE_NAMES.items()}
    return [inverse[m] for m in modules]


def test_rig_role_holds_the_devices_and_the_tracker():
    modules = run_cli.select_nodes(run_cli._graph(None), _args("--roles", "rig"))
    assert _names(modules) == ["actuator", "virtual_rig", "strain_gauge", "tail_tracker"]


def test_analysis_role_holds_model_comparator_estimator_and_monitor():
    modules = run_cli.select_nodes(run_cli._graph(None), _args("--roles", "analysis"))
    assert _names(modules) == ["model", "comparator", "estimator", "monitor"]


def test_both_roles_are_the_whole_graph_in_graph_order():
    graph = run_cli._graph(None)
    assert run_cli.select_nodes(graph, _args("--roles", "analysis,rig")) == graph


def test_nodes_selects_exactly_those_in_graph_order():
    modules = run_cli.select_nodes(run_cli._graph(None), _args("--nodes", "model,actuator"))
    assert _names(modules) == ["actuator", "model"]


def test_splitting_the_virtual_rig_from_its_gauge_says_why():
    with pytest.raises(ValueError, match="strain_gauge and virtual_rig must run on one host"):
        run_cli.select_nodes(run_cli._graph(None), _args("--nodes", "strain_gauge,model"))


def test_unknown_node_and_role_names_list_the_valid_ones(capsys):
    with pytest.raises(SystemExit):
        _args("--nodes", "actuator,thruster")
    assert "unknown node thruster; nodes: actuator" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        _args("--roles", "lab")
    assert "unknown role lab; roles: rig, analysis" in capsys.readouterr().err


def test_nodes_and_roles_exclude_each_other():
    with pytest.raises(SystemExit):
        _args("--nodes", "model", "--roles", "rig")


def test_the_analysis_nodes_share_one_process_and_the_devices_have_one_each():
    graph = run_cli._graph(None)
    units = run_cli.process_units(graph)
    analysis = tuple(run_cli.NODE_NAMES[n] for n in run_cli.PROCESS_GROUPS["analysis"])
    assert analysis in units
    singles = [u for u in units if isinstance(u, str)]
    assert _names(singles) == ["actuator", "virtual_rig", "strain_gauge", "tail_tracker"]
    assert run_cli.process_units(graph, grouped=False) == graph


@pytest.mark.parametrize(("argv", "per_node"), [((), False), (("--compose-analysis",), False),
                                                (("--process-per-node",), True)])
def test_process_per_node_is_the_only_way_out_of_the_composed_analysis_process(argv, per_node):
    args = _args(*argv)
    assert args.process_per_node is per_node


def test_process_per_node_and_single_process_exclude_each_other():
    with pytest.raises(SystemExit):
        _args("--process-per-node", "--single-process")


def test_a_group_of_one_selected_node_is_a_process_of_its_own():
    modules = run_cli.select_nodes(run_cli._graph(None), _args("--nodes", "model,actuator"))
    assert run_cli.process_units(modules) == modules
    two = run_cli.select_nodes(run_cli._graph(None), _args("--nodes", "monitor,model,actuator"))
    assert run_cli.process_units(two) == [run_cli.NODE_NAMES["actuator"],
                                          (run_cli.NODE_NAMES["model"],
                                           run_cli.NODE_NAMES["monitor"])]
