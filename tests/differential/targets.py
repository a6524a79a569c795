"""Start a mission-protocol target for the differential script: the bundled sim (either flavour),
ArduPilot SITL (Copter) or PX4 SITL (SIH quad). Each runs in a temp dir, with timeouts, and is
always killed on exit. Loopback only; our sockets bind port 0.

Real SITL is found through ``ARDUPILOT_SITL_DIR`` / ``PX4_SITL_DIR`` (default ``../shared/ardupilot``
and ``../shared/px4`` relative to the repository root); :func:`ardupilot_dir` / :func:`px4_dir`
return None (with the reason) when absent so that tests skip cleanly.
"""

from __future__ import annotations

import contextlib
import os
import random
import re
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import yaml

from tests.differential.wire_script import HOME_ALT_M, HOME_LAT_DEG, HOME_LON_DEG, Link, wait_for_autopilot, wait_for_home

REPO = Path(__file__).resolve().parents[2]
_PORT_RE = re.compile(r"listening on udpin:127\.0\.0\.1:(\d+)")

ARDUPILOT_EXTRA_PARM = """\
SERIAL0_PROTOCOL 2
SERIAL1_PROTOCOL 2
TERRAIN_ENABLE 0
SIM_ADSB_COUNT -1
AVD_ENABLE 0
"""


def _dir(env: str, default: str, probe: str) -> tuple[Path | None, str]:
    d = Path(os.environ.get(env) or (REPO.parent / default))
    if not (d / probe).exists():
        return None, f"{env} not set and no {probe} in {d} (real SITL absent)"
    return d, ""


def ardupilot_dir() -> tuple[Path | None, str]:
    return _dir("ARDUPILOT_SITL_DIR", "shared/ardupilot", "arducopter")


def px4_dir() -> tuple[Path | None, str]:
    return _dir("PX4_SITL_DIR", "shared/px4", "bin/px4")


class _Drain(threading.Thread):
    """Keeps a child's pipe empty (a full pipe would block it) and keeps the last lines."""

    def __init__(self, stream) -> None:  # type: ignore[no-untyped-def]
        super().__init__(daemon=True)
        self.stream = stream
        self.lines: list[str] = []
        self.start()

    def run(self) -> None:
        for line in self.stream:
            self.lines.append(line.rstrip("\n"))
            del self.lines[:-400]


def _kill(p: subprocess.Popen) -> None:  # type: ignore[type-arg]
    if p.poll() is None:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(p.pid, signal.SIGTERM)
        try:
            p.wait(timeout=5)
        except subprocess.TimeoutExpired:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(p.pid, signal.SIGKILL)
            p.wait(timeout=5)


def _free(port: int, kind: socket.SocketKind) -> bool:
    """Whether 127.0.0.1:port can be bound for ``kind`` (SOCK_DGRAM / SOCK_STREAM)."""
    s = socket.socket(socket.AF_INET, kind)
    try:
        s.bind(("127.0.0.1", port))
        return True
    except OSError:
        return False
    finally:
        s.close()


def _free_udp(port: int) -> bool:
    return _free(port, socket.SOCK_DGRAM)


def _free_tcp(port: int) -> bool:
    return _free(port, socket.SOCK_STREAM)


def diff_scenario(path: Path, *, north_m: float = 0.0) -> Path:
    """A scenario at the shared home with a short mission (the script replaces it anyway)."""
    data = {
        "name": "differential",
        "origin": {"lat_deg": HOME_LAT_DEG, "lon_deg": HOME_LON_DEG, "alt_amsl_m": HOME_ALT_M},
        "duration_s": 3600,
        "vehicle": {"type": "multirotor", "cruise_speed_mps": 8.0, "min_speed_mps": 0.0, "max_speed_mps": 15.0,
                    "start": {"north_m": north_m, "east_m": 0, "alt_m": 30, "heading_deg": 0, "speed_mps": 0.0}},
        "mission": [{"north_m": 0, "east_m": 0, "alt_m": 30}],
        "traffic": [],
    }
    path.write_text(yaml.safe_dump(data))
    return path


@contextlib.contextmanager
def sim_target(flavour: str, *extra_args: str, system_id: int = 1) -> Iterator[tuple[Link, Link]]:
    """``python -m sim_vehicle`` on ``udpin:127.0.0.1:0``; yields two connected links."""
    with tempfile.TemporaryDirectory(prefix="diff-sim-") as tmp:
        scen = diff_scenario(Path(tmp) / "s.yaml")
        p = subprocess.Popen([sys.executable, "-m", "sim_vehicle", "--scenario", str(scen), "--flavour", flavour,
                              "--mavlink", "udpin:127.0.0.1:0", "--speedup", "1", "--linger-s", "3600",
                              "--start-mode", "LOITER",
                              "--system-id", str(system_id), *extra_args],
                             stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=REPO,
                             env=dict(os.environ, PYTHONUNBUFFERED="1"), start_new_session=True)
        links: list[Link] = []
        try:
            assert p.stdout is not None
            port = 0
            deadline = time.monotonic() + 20
            while time.monotonic() < deadline:
                line = p.stdout.readline()
                if not line:
                    break
                m = _PORT_RE.search(line)
                if m:
                    port = int(m.group(1))
                    break
            if not port:
                raise RuntimeError("sim-vehicle did not start")
            _Drain(p.stdout)
            links = [Link(245, remote=("127.0.0.1", port)), Link(246, remote=("127.0.0.1", port))]
            for link in links:
                wait_for_autopilot(link, 10)
            wait_for_home(links[0], 10)
            yield links[0], links[1]
        finally:
            for link in links:
                link.close()
            _kill(p)


@contextlib.contextmanager
def ardupilot_target(directory: Path, vehicle: str = "arducopter", boot_timeout_s: float = 60.0) -> Iterator[tuple[Link, Link]]:
    """ArduPilot SITL with serial0 and serial1 as UDP clients of two sockets of ours."""
    a, b = Link(245), Link(246)
    model, parm = ("quad", "copter.parm") if vehicle == "arducopter" else ("plane", "plane.parm")
    with tempfile.TemporaryDirectory(prefix="diff-ap-") as tmp:
        extra = Path(tmp) / "extra.parm"
        extra.write_text(ARDUPILOT_EXTRA_PARM)
        # -I N shifts SITL's fixed TCP/UDP ports: pick an instance whose ports are free.
        inst = next((n for n in random.sample(range(20, 90), 70)
                     if _free_tcp(5760 + 10 * n) and _free_udp(5501 + 10 * n) and _free_tcp(5762 + 10 * n)), 20)
        cmd = [str(directory / vehicle), "--model", model, "--speedup", "1",
               "--home", f"{HOME_LAT_DEG},{HOME_LON_DEG},{HOME_ALT_M},0",
               "--defaults", f"{directory / parm},{extra}", f"-I{inst}", "--sysid", "1",
               "--serial0", f"udpclient:127.0.0.1:{a.port}", "--serial1", f"udpclient:127.0.0.1:{b.port}",
               "--serial2", "none", "-w"]
        p = subprocess.Popen(cmd, cwd=tmp, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                             stdin=subprocess.DEVNULL, start_new_session=True)
        _Drain(p.stdout)
        try:
            wait_for_autopilot(a, boot_timeout_s)
            wait_for_autopilot(b, 20)
            wait_for_home(a, boot_timeout_s)
            yield a, b
        finally:
            a.close()
            b.close()
            _kill(p)


def _px4_package(directory: Path, dest: Path) -> Path:
    """A private view of the PX4 package whose ``bin/px4-*`` command aliases are symlinks to
    ``bin/px4``: the startup script runs them, and a copy of the package that turned the
    symlinks into plain files (``px4-param`` containing the text ``px4``) cannot boot."""
    (dest / "bin").mkdir(parents=True)
    real = (directory / "bin" / "px4").resolve()
    for entry in (directory / "bin").iterdir():
        flattened = entry.is_file() and not entry.is_symlink() and entry.stat().st_size < 16 \
            and entry.read_bytes().strip() == b"px4"
        (dest / "bin" / entry.name).symlink_to(real if flattened else entry.resolve())
    (dest / "etc").symlink_to((directory / "etc").resolve())
    (dest / "run-sih.sh").symlink_to((directory / "run-sih.sh").resolve())
    return dest


@contextlib.contextmanager
def px4_target(directory: Path, boot_timeout_s: float = 60.0, model: str = "quad") -> Iterator[tuple[Link, Link]]:
    """PX4 SIH (quad or plane); link a talks to the onboard (API) port, link b to the
    ground-station port."""
    inst = next((n for n in random.sample(range(5, 60), 55)
                 if _free_udp(14540 + n) and _free_udp(14580 + n) and _free_udp(18570 + n) and _free_udp(14280 + n)), 5)
    a = Link(245, remote=("127.0.0.1", 14580 + inst))
    b = Link(246, remote=("127.0.0.1", 18570 + inst))
    with tempfile.TemporaryDirectory(prefix="diff-px4-") as tmp:
        pkg = _px4_package(directory, Path(tmp) / "pkg")
        env = dict(os.environ, PX4_WORKDIR=str(Path(tmp) / "wd"), PX4_HOME_LAT=str(HOME_LAT_DEG),
                   PX4_HOME_LON=str(HOME_LON_DEG), PX4_HOME_ALT=str(HOME_ALT_M))
        p = subprocess.Popen(["sh", str(pkg / "run-sih.sh"), model, str(inst)], cwd=tmp, env=env,
                             stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, errors="replace", stdin=subprocess.DEVNULL,
                             start_new_session=True)
        d = _Drain(p.stdout)
        try:
            wait_for_autopilot(a, boot_timeout_s)
            wait_for_autopilot(b, 20)
            wait_for_home(a, boot_timeout_s)
            yield a, b
        except BaseException:
            sys.stderr.write("\n".join(d.lines[-40:]) + "\n")
            raise
        finally:
            a.close()
            b.close()
            _kill(p)
