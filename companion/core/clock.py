"""The vehicle's clock, estimated from telemetry time stamps (``time_boot_ms``). Pure.

Why: the companion's predictions (dead reckoning, times to closest approach, decision cycles)
must run on the same time base as the velocities they use. On a real autopilot that is wall
time; a SITL run faster than real time (``sim-vehicle --speedup K``) reports sim time in
``time_boot_ms`` and sim-time velocities, so the companion must follow the vehicle's clock, not
its own. Between time stamps the clock is extrapolated at the estimated rate (vehicle seconds per
wall second, 1.0 for real hardware).

A ``time_boot_ms`` that jumps backwards means the autopilot rebooted: :meth:`observe` returns
True so the caller can reset state that depended on the old time base.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass
class VehicleClock:
    rate: float = 1.0  # vehicle seconds per wall second (estimated)
    _wall0: float | None = None
    _veh0: float = 0.0
    _last_wall: float | None = None
    _last_veh: float = 0.0
    reboots: int = 0
    _last_now: float = float("-inf")

    #: Window over which the rate is estimated (wall seconds); short enough to follow a change.
    RATE_WINDOW_S = 1.0

    def observe(self, wall_s: float, time_boot_ms: int) -> bool:
        """Feed one telemetry time stamp received at ``wall_s``. Returns True on a reboot."""
        veh = time_boot_ms / 1000.0
        rebooted = False
        if self._last_wall is not None and veh + 1.0 < self._last_veh:
            self.reboots += 1
            rebooted = True
            self._wall0 = None
            self._last_now = float("-inf")
        if self._wall0 is None:
            self._wall0, self._veh0 = wall_s, veh
        elif wall_s - self._wall0 >= self.RATE_WINDOW_S:
            est = (veh - self._veh0) / (wall_s - self._wall0)
            if est > 0:
                self.rate = est
            self._wall0, self._veh0 = wall_s, veh
        self._last_wall, self._last_veh = wall_s, veh
        return rebooted

    @property
    def synced(self) -> bool:
        return self._last_wall is not None

    def now(self, wall_s: float) -> float:
        """Vehicle time (seconds since its boot) at wall time ``wall_s``; never goes backwards
        between reboots (a new rate estimate must not reorder decisions)."""
        if self._last_wall is None:
            return wall_s
        t = self._last_veh + max(0.0, wall_s - self._last_wall) * self.rate
        self._last_now = max(self._last_now, t)
        return self._last_now

    def wall_interval(self, vehicle_s: float) -> float:
        """The wall time that ``vehicle_s`` seconds of vehicle time take."""
        return vehicle_s / max(self.rate, 1e-3)
