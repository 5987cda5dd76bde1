"""`robochlam view` and `robochlam run --view`: options, validation, what the view process gets."""

import argparse

import pytest

from robochlam_nodes.cli import view
from robochlam_nodes.cli.main import build_parser


def _args(*argv):
    parser, _ = build_parser()
    return parser.parse_args(list(argv))


def test_view_defaults_to_loopback_and_the_usual_ports():
    args = _args("view")
    assert (args.view_host, args.view_port, args.web_port) == ("127.0.0.1", 8765, 8080)
    assert view.view_parameters(args) == {"view_host": "127.0.0.1", "view_port": 8765,
                                          "web_port": 8080}


def test_run_takes_the_same_view_options():
    args = _args("run", "--view", "--view-port", "9000", "--web-port", "9001")
    assert args.view is True
    assert view.view_ros_arguments(args) == ["-p", "view_host:=127.0.0.1", "-p",
                                             "view_port:=9000", "-p", "web_port:=9001"]
    assert _args("run").view is False


def test_bad_ports_and_short_tokens_are_refused():
    with pytest.raises(ValueError, match="--web-port"):
        view.view_parameters(_args("view", "--web-port", "70000"))
    with pytest.raises(ValueError, match="8 characters"):
        view.view_parameters(_args("view", "--token", "abc"))


def test_the_token_reaches_the_view_process_by_environment_only(monkeypatch):
    monkeypatch.delenv(view.TOKEN_ENV, raising=False)
    args = _args("run", "--view", "--token", "lab-secret-1")
    assert "lab-secret-1" not in " ".join(view.view_ros_arguments(args))
    env = view.view_environment(args, {"PATH": "/bin", view.TOKEN_ENV: "old"})
    assert env == {"PATH": "/bin", view.TOKEN_ENV: "lab-secret-1"}
    no_token = view.view_environment(_args("view"), {view.TOKEN_ENV: "stale"})
    assert view.TOKEN_ENV not in no_token


def test_a_wide_binding_is_warned_about(capsys):
    view.warn_if_wide(argparse.Namespace(view_host="127.0.0.1", token=None))
    assert capsys.readouterr().err == ""
    view.warn_if_wide(argparse.Namespace(view_host="0.0.0.0", token=None))
    err = capsys.readouterr().err
    assert "WARNING" in err and "0.0.0.0" in err and "controls are off" in err
