import pytest

from robochlam_nodes.cli import main as cli


def test_help_lists_every_design_command(capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main(["--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    for name in ("run", "record", "replay", "analyze", "model", "track", "sweep", "bench"):
        assert name in out


def test_every_command_has_its_module_with_add_arguments_and_run():
    _, modules = cli.build_parser()
    assert set(modules) == set(cli.COMMANDS)
    for module in modules.values():
        assert callable(module.add_arguments) and callable(module.run)


def test_user_errors_print_error_and_exit_one(capsys):
    assert cli.main(["run", "--duration", "-1"]) == 1
    assert capsys.readouterr().err.startswith("ERROR: --duration must be > 0 s")


def test_unknown_dds_mode_is_refused(capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main(["--dds", "everywhere", "run"])
    assert exc.value.code == 2
