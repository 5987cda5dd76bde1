"""The pty base of the test devices: the stable symlink, unplug/replug, a bounded thread."""

from __future__ import annotations

import os
import threading

import pytest

from robochlam_nodes.devices.pty import PtyDevice
from robochlam_nodes.rig.errors import DeviceError

pytestmark = pytest.mark.timeout(30)


class Echo(PtyDevice):
    """Writes back what it reads; ``stubborn`` makes its thread ignore the stop."""

    def __init__(self, link_path=None, *, stubborn: threading.Event | None = None) -> None:
        super().__init__(link_path, name="echo")
        self.stubborn = stubborn

    def _serve(self) -> None:
        if self.stubborn is not None:
            self.stubborn.wait(10.0)
        while not self._halt.is_set():
            data = self._receive(0.01)
            if data:
                self._write_to_host(data)


def _talk(port: str, data: bytes) -> bytes:
    fd = os.open(port, os.O_RDWR | os.O_NOCTTY)
    try:
        os.write(fd, data)
        got = b""
        while len(got) < len(data):
            got += os.read(fd, 64)
        return got
    finally:
        os.close(fd)


def test_the_symlink_points_at_the_pty_and_a_replug_is_a_new_pty(tmp_path):
    link = tmp_path / "dev"
    with Echo(link) as device:
        first = device.pty
        assert os.readlink(link) == first and device.port == str(link)
        assert _talk(device.port, b"ping\n") == b"ping\n"
        device.disconnect()
        device.disconnect()  # idempotent
        assert not link.exists() and not device.connected
        with pytest.raises(DeviceError, match="disconnected"):
            _ = device.pty
        device.connect()
        assert os.readlink(link) == device.pty
        assert _talk(device.port, b"again\n") == b"again\n"
    assert not link.exists() and not device.running
    assert not (tmp_path / "dev.new").exists()


def test_without_a_link_the_port_is_the_pty_itself():
    with Echo() as device:
        assert device.port == device.pty and device.pty.startswith("/dev/")


def test_a_second_start_is_refused_and_stop_is_idempotent(tmp_path):
    device = Echo(tmp_path / "dev")
    device.start()
    with pytest.raises(DeviceError, match="already running"):
        device.start()
    device.stop()
    device.stop()
    assert not device.running and not device.connected


def test_a_thread_that_does_not_stop_in_time_is_an_error(tmp_path):
    release = threading.Event()
    device = Echo(tmp_path / "dev", stubborn=release)
    device.start()
    with pytest.raises(DeviceError, match=r"did not stop within 0\.05 s"):
        device.stop(timeout_s=0.05)
    assert device.running  # still owned: a later stop joins it
    release.set()
    device.stop()
    assert not device.running and not device.connected
