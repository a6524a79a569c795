"""The lane's process start (no SITL needed): a transient EFAULT from exec is tried once more,
any other start failure is raised at once; the companion's UDP port is reserved, not guessed."""

from __future__ import annotations

import errno
import subprocess
import sys

import pytest

from tests.autopilot import sitl


def test_an_exec_that_fails_with_efault_is_tried_once_more(monkeypatch):
    real, calls = subprocess.Popen, []

    def flaky(cmd, **kwargs):  # noqa: ANN001, ANN003
        calls.append(cmd)
        if len(calls) == 1:
            raise OSError(errno.EFAULT, "Bad address", cmd[0])
        return real(cmd, **kwargs)

    monkeypatch.setattr(sitl.subprocess, "Popen", flaky)
    p = sitl._spawn([sys.executable, "-c", "pass"], stdout=subprocess.DEVNULL)
    assert p.wait(timeout=30) == 0 and len(calls) == 2


def test_other_start_failures_are_not_retried(monkeypatch):
    calls = []

    def missing(cmd, **kwargs):  # noqa: ANN001, ANN003
        calls.append(cmd)
        raise FileNotFoundError(errno.ENOENT, "No such file or directory", cmd[0])

    monkeypatch.setattr(sitl.subprocess, "Popen", missing)
    with pytest.raises(FileNotFoundError):
        sitl._spawn(["/nonexistent/arduplane"])
    assert len(calls) == 1


def test_a_reserved_companion_port_is_held_until_released_and_lies_below_the_ephemeral_range():
    import socket

    a, b = sitl.reserve_udp_port(), sitl.reserve_udp_port()
    try:
        assert a.port != b.port
        assert all(sitl._RESERVED_RANGE[0] <= r.port < sitl._ephemeral_low() for r in (a, b))
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            with pytest.raises(OSError):
                s.bind(("127.0.0.1", a.port))  # held: nobody else gets it while the SITL starts
        assert a.release() == a.port and a.release() == a.port  # idempotent
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.bind(("127.0.0.1", a.port))  # released: the companion binds it
    finally:
        a.release()
        b.release()
