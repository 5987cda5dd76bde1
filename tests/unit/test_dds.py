import xml.etree.ElementTree as ET

import pytest

from robochlam_nodes.ros.dds import (
    PROFILE_ENV,
    DdsMode,
    dds_environment,
    describe_environment,
    fastdds_profile,
    parse_dds_mode,
)

NS = "{http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles}"


def _profile(env: dict[str, str]) -> ET.Element:
    return ET.parse(env[PROFILE_ENV]).getroot()


def _whitelist(root: ET.Element) -> list[str]:
    return [a.text for w in root.iter(f"{NS}interfaceWhiteList") for a in w]


def test_loopback_mode_points_fast_dds_at_the_packaged_profile():
    env = dds_environment("loopback", {"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"})
    profile = env[PROFILE_ENV]
    text = open(profile).read()
    assert "<useBuiltinTransports>false</useBuiltinTransports>" in text
    assert "<address>127.0.0.1</address>" in text
    # LOCALHOST discovery range would add an unrestricted UDP transport.
    assert "ROS_AUTOMATIC_DISCOVERY_RANGE" not in env


def test_packaged_profile_is_well_formed_xml():
    # Fast DDS's parser forgives "--" inside a comment; other XML tools do not.
    root = _profile(dds_environment("loopback"))
    assert root.tag == f"{NS}dds"


def test_system_mode_keeps_a_lab_profile():
    env = dds_environment("system", {PROFILE_ENV: "/etc/lab/fastdds.xml"})
    assert env[PROFILE_ENV] == "/etc/lab/fastdds.xml"


def test_system_mode_leaves_every_user_variable_untouched():
    user = {
        "ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET",
        "ROS_STATIC_PEERS": "192.0.2.7",
        "FASTDDS_BUILTIN_TRANSPORTS": "LARGE_DATA",
        "ROS_DOMAIN_ID": "42",
    }
    assert dds_environment("system", user) == user


def test_start_report_names_the_mode_and_every_dds_variable():
    line = describe_environment(
        "system", {"ROS_DOMAIN_ID": "42", "FASTDDS_BUILTIN_TRANSPORTS": "LARGE_DATA", "HOME": "/"}
    )
    assert line.startswith("DDS system:")
    assert "ROS_DOMAIN_ID=42" in line and "FASTDDS_BUILTIN_TRANSPORTS=LARGE_DATA" in line
    assert "HOME" not in line


def test_interface_mode_whitelists_the_interface_and_loopback():
    env = dds_environment("interface:lo", {"FASTDDS_BUILTIN_TRANSPORTS": "UDPv4"})
    root = _profile(env)
    assert _whitelist(root) == ["127.0.0.1"]
    assert "FASTDDS_BUILTIN_TRANSPORTS" not in env
    # Multicast discovery stays on (no explicit metatraffic locators).
    assert not list(root.iter(f"{NS}metatrafficUnicastLocatorList"))


def test_interface_mode_names_a_missing_interface():
    with pytest.raises(ValueError, match=r"'nosuch0' does not exist here \(interfaces: .*lo"):
        dds_environment("interface:nosuch0", {})


def test_peers_profile_has_unicast_discovery_only():
    root = ET.fromstring(fastdds_profile(["192.0.2.1"], peers=["192.0.2.2", "192.0.2.3"]))
    peers = [a.text for p in root.iter(f"{NS}initialPeersList") for a in p.iter(f"{NS}address")]
    assert peers == ["127.0.0.1", "192.0.2.2", "192.0.2.3"]
    # An explicit metatraffic unicast list switches the default multicast locators off.
    assert len(list(root.iter(f"{NS}metatrafficUnicastLocatorList"))) == 1
    assert _whitelist(root) == ["127.0.0.1", "192.0.2.1"]
    sizes = [int(e.text) for e in root.iter(f"{NS}receiveBufferSize")]
    assert sizes and sizes[0] >= 4 * 1024 * 1024


def test_peers_mode_binds_the_address_that_routes_to_the_peer():
    env = dds_environment("peers:127.0.0.1", {})
    assert _whitelist(_profile(env)) == ["127.0.0.1"]


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("wan", "dds mode must be one of"),
        ("interface", "needs a list"),
        ("peers:", "needs a list"),
        ("peers:rig-pc", "'rig-pc' is not an IPv4 address"),
        ("loopback:lo", "takes no list"),
    ],
)
def test_malformed_modes_are_errors_saying_why(text, message):
    with pytest.raises(ValueError, match=message):
        parse_dds_mode(text)


def test_mode_round_trips_through_its_text():
    mode = parse_dds_mode("interface: eth0 ,eth1")
    assert mode == DdsMode("interface", ("eth0", "eth1"))
    assert parse_dds_mode(str(mode)) == mode


@pytest.mark.parametrize("mode", ["loopback", "interface:lo"])
def test_a_confined_mode_without_shared_memory_offers_udp_alone_on_the_same_addresses(mode):
    shared = _profile(dds_environment(mode))
    udp_only = _profile(dds_environment(mode, {}, shared_memory=False))
    types = [t.text for t in udp_only.iter(f"{NS}type")]
    assert types == ["UDPv4"]
    assert [t.text for t in udp_only.iter(f"{NS}transport_id")] == ["robochlam_udp"] * 2
    assert "SHM" in [t.text for t in shared.iter(f"{NS}type")]
    assert _whitelist(udp_only) == _whitelist(shared) == ["127.0.0.1"]
    assert udp_only.find(f".//{NS}useBuiltinTransports").text == "false"


def test_system_mode_without_shared_memory_still_leaves_the_user_profile():
    env = dds_environment("system", {PROFILE_ENV: "/etc/lab/fastdds.xml"}, shared_memory=False)
    assert env[PROFILE_ENV] == "/etc/lab/fastdds.xml"
