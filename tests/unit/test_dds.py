import pytest

from robochlam_nodes.ros.dds import PROFILE_ENV, dds_environment


def test_loopback_mode_points_fast_dds_at_the_packaged_profile():
    env = dds_environment("loopback", {"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"})
    profile = env[PROFILE_ENV]
    text = open(profile).read()
    assert "<useBuiltinTransports>false</useBuiltinTransports>" in text
    assert "<address>127.0.0.1</address>" in text
    # LOCALHOST discovery range would add an unrestricted UDP transport.
    assert "ROS_AUTOMATIC_DISCOVERY_RANGE" not in env


def test_system_mode_keeps_a_lab_profile():
    env = dds_environment("system", {PROFILE_ENV: "/etc/lab/fastdds.xml"})
    assert env[PROFILE_ENV] == "/etc/lab/fastdds.xml"


def test_unknown_mode_is_an_error():
    with pytest.raises(ValueError, match="dds mode must be one of"):
        dds_environment("wan", {})
