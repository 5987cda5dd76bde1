"""Fixtures of the firmware tests: the AVR build and the devices running in simavr.

The firmware is compiled with the Debian AVR toolchain (firmware/Makefile); each device runs in
its harness (firmware/sim), whose UART is a pty the project's own serial backends open. A
machine without the toolchain skips these tests and says which packages are missing
(firmware/setup.sh installs them).
"""

from __future__ import annotations

import fcntl
import os
import re
import shutil
import signal
import subprocess
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
FIRMWARE = ROOT / "firmware"
BUILD = FIRMWARE / "build"

# package -> a file it installs
_PACKAGES = {
    "gcc-avr": "/usr/bin/avr-gcc",
    "avr-libc": "/usr/lib/avr/include/avr/io.h",
    "arduino-core-avr": "/usr/share/arduino/hardware/arduino/avr/cores/arduino/Arduino.h",
    "libsimavr-dev": "/usr/include/simavr/sim_avr.h",
}


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line(
        "markers", "firmware: needs the AVR toolchain and simavr (firmware/setup.sh)"
    )


def missing_packages() -> list[str]:
    """The Debian packages the firmware tests need that are not installed."""
    missing = [pkg for pkg, path in _PACKAGES.items() if not Path(path).exists()]
    if shutil.which("cc") is None:
        missing.append("gcc")
    return missing


@pytest.fixture(scope="session")
def firmware_build() -> Path:
    """The build directory with both ELFs and both harnesses (built here if out of date)."""
    missing = missing_packages()
    if missing:
        pytest.skip(f"firmware toolchain not installed (Debian packages {', '.join(missing)}); "
                    "run firmware/setup.sh as root")
    # One build at a time: pytest-xdist workers each run this fixture (make is idempotent).
    BUILD.mkdir(exist_ok=True)
    with open(BUILD / ".pytest-build.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        proc = subprocess.run(["make", "-C", str(FIRMWARE), "all"], capture_output=True,
                              text=True, timeout=600, check=False)
    assert proc.returncode == 0, f"firmware build failed:\n{proc.stdout}\n{proc.stderr}"
    return BUILD


class SimDevice:
    """One harness process; its standard output goes to a log the test reads.

    Args:
        argv: The harness command line.
        log_path: Where its output goes.
        stdin: Give the harness a pipe as standard input (``popen.stdin``), else /dev/null.
    """

    def __init__(self, argv: list[str], log_path: Path, stdin: bool = False) -> None:
        self.log_path = log_path
        self._log = open(log_path, "w")  # closed by stop()
        self.popen = subprocess.Popen(argv, stdout=self._log, stderr=subprocess.STDOUT,
                                      stdin=subprocess.PIPE if stdin else subprocess.DEVNULL,
                                      start_new_session=True)
        deadline = time.monotonic() + 30.0
        while (match := re.search(r"^pty (\S+)$", self.output(), re.M)) is None:
            if self.popen.poll() is not None:
                raise AssertionError(f"harness exited before opening its pty:\n{self.output()}")
            if time.monotonic() > deadline:
                raise TimeoutError(f"harness printed no pty within 30 s:\n{self.output()}")
            time.sleep(0.02)
        self.port = match.group(1)

    def output(self) -> str:
        """All the harness printed so far."""
        return self.log_path.read_text(errors="replace")

    def records(self, kind: str) -> list[list[float]]:
        """The numeric fields of every complete ``kind ...`` line printed so far."""
        text = self.output()
        text = text[: text.rfind("\n") + 1]  # the last line may still be being written
        return [[float(x) for x in line.split()[1:]]
                for line in text.splitlines() if line.startswith(kind + " ")]

    def wait_until(self, condition, timeout_s: float, what: str) -> None:
        """Poll ``condition()`` until it holds; TimeoutError after ``timeout_s``."""
        deadline = time.monotonic() + timeout_s
        while not condition():
            if self.popen.poll() is not None:
                raise AssertionError(f"harness exited while waiting for {what}:\n{self.output()}")
            if time.monotonic() > deadline:
                raise TimeoutError(f"{what} did not happen within {timeout_s} s")
            time.sleep(0.02)

    def stop(self, timeout_s: float = 10.0) -> int:
        """SIGTERM, bounded wait (SIGKILL on timeout); the exit code."""
        try:
            if self.popen.poll() is None:
                self.popen.send_signal(signal.SIGTERM)
            try:
                return self.popen.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                os.killpg(self.popen.pid, signal.SIGKILL)
                self.popen.wait(timeout=timeout_s)
                raise AssertionError("harness did not stop on SIGTERM") from None
        finally:
            self._log.close()
            if self.popen.stdin is not None:
                self.popen.stdin.close()


@pytest.fixture
def sim_devices(firmware_build: Path, tmp_path: Path) -> Iterator:
    """A factory ``start(device, *options, variant=device, stdin=False)`` of harnesses, stopped
    at teardown.

    ``variant`` names the build directory of the ELF (``gauge115200``: the gauge at 115200 baud);
    ``stdin`` gives the harness a pipe to write to (``sim.popen.stdin``).
    """
    started: list[SimDevice] = []

    def start(device: str, *options: str, variant: str | None = None,
              stdin: bool = False) -> SimDevice:
        argv = [str(firmware_build / "sim" / f"{device}_sim"),
                str(firmware_build / (variant or device) / f"{device}.elf"), *options]
        sim = SimDevice(argv, tmp_path / f"{device}_sim_{len(started)}.log", stdin=stdin)
        started.append(sim)
        return sim

    try:
        yield start
    finally:
        for sim in started:
            if sim.popen.poll() is None:
                sim.stop()
