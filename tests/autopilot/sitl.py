"""Start ArduPilot (Plane, Copter) and PX4 SIH (quad, plane) SITL for one flight.

Each instance runs in its own temporary directory, is bounded by the caller's deadline and is
always killed on exit. ArduPilot SITL exits when its parent exits, so a crashed test run cannot
leave one behind; PX4 is started in its own process group and killed with it.
"""

from __future__ import annotations

import contextlib
import ctypes
import errno
import os
import signal
import socket
import subprocess
import threading
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]

# Instance numbers shift every fixed port. ArduPilot: start high so that a developer's own SITL
# on -I0 is left alone. PX4: only 0-9 get their own onboard port (PX4's startup script gives
# every instance above 9 the same one, 14549), so 1-9, skipping any whose ports are taken.
_INSTANCE_LOCK = threading.Lock()
_next = {"ardupilot": 20 + (os.getpid() % 7) * 10, "px4": 1 + os.getpid() % 9}
_RANGES = {"ardupilot": (20, 200), "px4": (1, 10)}


def ardupilot_dir() -> Path | None:
    """ArduPilot SITL binaries: ``ARDUPILOT_SITL_DIR``, else ``../shared/ardupilot`` beside the repo."""
    return _find("ARDUPILOT_SITL_DIR", "ardupilot", ("arducopter", "arduplane"))


def px4_dir() -> Path | None:
    """PX4 SITL (``bin/px4`` and its ROMFS ``etc/``): ``PX4_SITL_DIR``, else ``../shared/px4``."""
    return _find("PX4_SITL_DIR", "px4", ("bin/px4", "etc/init.d-posix/rcS"))


def _find(var: str, name: str, needed: tuple[str, ...]) -> Path | None:
    raw = os.environ.get(var)
    d = Path(raw) if raw else ROOT.parent / "shared" / name
    if all((d / n).exists() for n in needed):
        return d
    return None


def _udp_free(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def _tcp_free(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def _spawn(cmd: list[str], **kwargs) -> subprocess.Popen:  # noqa: ANN003 - Popen's own keywords
    """``subprocess.Popen``, tried once more after 0.5 s if the exec fails with EFAULT ("Bad
    address"): one fresh-clone CI run had that from ArduPlane's exec, a transient fault of the
    machine (the same binary and arguments ran in every other flight). Other errors raise."""
    try:
        return subprocess.Popen(cmd, **kwargs)
    except OSError as exc:
        if exc.errno != errno.EFAULT:
            raise
        time.sleep(0.5)
        return subprocess.Popen(cmd, **kwargs)


#: Where :func:`reserve_udp_port` picks from: below the kernel's ephemeral range, above every
#: SITL's fixed ports (ArduPilot 5760-7800 and 5500-7500 for the instances used here, PX4 14xxx/18xxx).
_RESERVED_RANGE = (20000, 32000)
_reserved_next = [_RESERVED_RANGE[0] + (os.getpid() * 97) % (_RESERVED_RANGE[1] - _RESERVED_RANGE[0])]


def _ephemeral_low() -> int:
    try:
        return int(Path("/proc/sys/net/ipv4/ip_local_port_range").read_text().split()[0])
    except (OSError, ValueError, IndexError):
        return 32768


@dataclass
class UdpReservation:
    """A loopback UDP port held by a bound socket until :meth:`release` (then the companion, a
    separate process, binds it)."""

    port: int
    sock: socket.socket | None

    def release(self) -> int:
        if self.sock is not None:
            self.sock.close()
            self.sock = None
        return self.port


def reserve_udp_port() -> UdpReservation:
    """A free loopback UDP port for a listener that starts later in another process, held until
    :meth:`UdpReservation.release`.

    Not a port bound to 0 and released: that comes from the kernel's ephemeral range, and in the
    tens of seconds between releasing it and the companion binding it, a socket opened meanwhile
    (a parallel flight's SITL or client) can be given the same port ("Address already in use";
    one fresh-clone lane run lost a flight to it). This one lies below the ephemeral range, so no
    such socket can take it, and it is held until the moment it is handed over."""
    lo, hi = _RESERVED_RANGE[0], min(_RESERVED_RANGE[1], _ephemeral_low())
    with _INSTANCE_LOCK:
        for _ in range(hi - lo):
            port = _reserved_next[0]
            _reserved_next[0] = lo + (port + 1 - lo) % (hi - lo)
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            try:
                s.bind(("127.0.0.1", port))
            except OSError:
                s.close()
                continue
            return UdpReservation(port=port, sock=s)
    raise RuntimeError(f"no free UDP port in {lo}-{hi}")


def take_instance(family: str, ports_for) -> int:
    """The next ``family`` ("ardupilot" | "px4") instance number whose fixed ports
    (``ports_for(n)`` -> [("udp"|"tcp", port)]) are free."""
    lo, hi = _RANGES[family]
    with _INSTANCE_LOCK:
        for _ in range(hi - lo):
            n = _next[family]
            _next[family] = lo + (n + 1 - lo) % (hi - lo)
            if all((_udp_free(p) if kind == "udp" else _tcp_free(p)) for kind, p in ports_for(n)):
                return n
    raise RuntimeError(f"no free {family} SITL instance number: their fixed ports are all taken")


def die_with_parent() -> None:
    """preexec_fn: SIGTERM when the test process dies (PX4 and the companion do not exit with
    their parent on their own; ArduPilot SITL does)."""
    with contextlib.suppress(Exception):
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG


@dataclass
class Process:
    """A SITL process and its log."""

    popen: subprocess.Popen
    log_path: Path

    def alive(self) -> bool:
        return self.popen.poll() is None

    def stop(self) -> None:
        if self.popen.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(self.popen.pid, signal.SIGTERM)
            try:
                self.popen.wait(timeout=5)
            except subprocess.TimeoutExpired:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(self.popen.pid, signal.SIGKILL)
                self.popen.wait(timeout=5)

    def log_tail(self, n: int = 30) -> str:
        try:
            return "\n".join(self.log_path.read_text(errors="replace").splitlines()[-n:])
        except OSError:
            return ""


ARDUPILOT_EXTRA = """\
ADSB_TYPE 1
AVD_ENABLE 0
SIM_ADSB_COUNT -1
SERIAL0_PROTOCOL 2
SERIAL1_PROTOCOL 2
TERRAIN_ENABLE 0
MAV1_ADSB 5
MAV2_ADSB 5
MAV1_POSITION 10
MAV1_EXT_STAT 2
MAV1_EXTRA1 4
MAV1_EXTRA3 2
"""


def start_ardupilot(kind: str, workdir: Path, *, gcs_port: int, companion_port: int | None,
                    home: tuple[float, float, float], speedup: int, extra_params: str = "") -> tuple[Process, int]:
    """Start ArduPlane (``kind`` "plane") or ArduCopter ("copter") sending to ``gcs_port``
    (serial0) and ``companion_port`` (serial1). Returns the process and its instance number."""
    d = ardupilot_dir()
    assert d is not None
    binary, model, parm = {"plane": ("arduplane", "plane", "plane.parm"),
                           "copter": ("arducopter", "quad", "copter.parm")}[kind]
    n = take_instance("ardupilot", lambda i: [("tcp", 5760 + 10 * i), ("tcp", 5762 + 10 * i), ("tcp", 5763 + 10 * i),
                                 ("udp", 5501 + 10 * i), ("udp", 5502 + 10 * i)])
    extra = workdir / "extra.parm"
    extra.write_text(ARDUPILOT_EXTRA + extra_params)
    serial1 = f"udpclient:127.0.0.1:{companion_port}" if companion_port else "none"
    cmd = [str(d / binary), "--model", model, "--speedup", str(speedup),
           "--home", f"{home[0]},{home[1]},{home[2]},0",
           "--defaults", f"{d / parm},{extra}", f"-I{n}", "--sysid", "1",
           "--serial0", f"udpclient:127.0.0.1:{gcs_port}", "--serial1", serial1, "--serial2", "none", "-w"]
    log_path = workdir / "sitl.log"
    with open(log_path, "wb") as log:
        p = _spawn(cmd, cwd=workdir, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                   start_new_session=True)
    return Process(p, log_path), n


def px4_ports(n: int) -> list[tuple[str, int]]:
    return [("udp", 14540 + n), ("udp", 14580 + n), ("udp", 18570 + n), ("udp", 14280 + n), ("udp", 14030 + n)]


def start_px4(kind: str, workdir: Path, *, home: tuple[float, float, float], speed_factor: int) -> tuple[Process, int]:
    """Start PX4 SIH (``kind`` "quad" or "plane"). Instance N: the companion listens on
    14540+N, the ground station talks to 18570+N, system id N+1."""
    d = px4_dir()
    assert d is not None
    n = take_instance("px4", lambda i: px4_ports(i) + [("tcp", 4560 + i)])
    model = {"quad": "10040", "plane": "10041"}[kind]  # sihsim_quadx, sihsim_airplane
    # The startup script calls the px4-* command aliases, which must be symlinks to px4; a copy
    # of the folder that turned them into small text files (as tar/cp without -a can) would fail
    # with "Permission denied", so the instance gets its own alias folder.
    bindir = workdir / "px4-bin"
    bindir.mkdir()
    (bindir / "px4").symlink_to(d / "bin" / "px4")
    for f in (d / "bin").iterdir():
        if f.name.startswith("px4-"):
            (bindir / f.name).symlink_to(f if f.suffix == ".sh" else "px4")
    rootfs = workdir / "px4"
    rootfs.mkdir()
    env = dict(os.environ, PX4_SYS_AUTOSTART=model, PX4_HOME_LAT=f"{home[0]}", PX4_HOME_LON=f"{home[1]}",
               PX4_HOME_ALT=f"{home[2]}", PX4_SIM_SPEED_FACTOR=str(speed_factor),
               PATH=f"{bindir}{os.pathsep}{os.environ.get('PATH', '/usr/bin:/bin')}")
    log_path = workdir / "sitl.log"
    with open(log_path, "wb") as log:
        p = _spawn([str(bindir / "px4"), "-d", "-i", str(n), str(d / "etc")], cwd=rootfs, env=env,
                   stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, start_new_session=True,
                   preexec_fn=die_with_parent)
    return Process(p, log_path), n
