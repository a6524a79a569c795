"""Scripted planners for supervisor tests: the avoidance and the restore come at fixed times, so
each test is about the supervisor, not about planning (and runs fast)."""

from __future__ import annotations

from companion.core.model import Manoeuvre, ThreatLevel, Waypoint
from companion.planner import AvoidancePlan, Decision


class ScriptedPlanner:
    """Plans one avoidance at ``avoid_at_s`` (vehicle time) 400 m ahead and 300 m to the left
    (``speed_mps``: a speed manoeuvre instead), keeps it, and restores at ``restore_at_s``.
    ``refire``: plan again after a reset (a failed upload)."""

    def __init__(self, *, avoid_at_s: float = 3.0, restore_at_s: float | None = None,
                 speed_mps: float | None = None, refire: bool = False) -> None:
        self.avoid_at_s, self.restore_at_s = avoid_at_s, restore_at_s
        self.speed_mps, self.refire = speed_mps, refire
        self.fired = 0
        self.active = False
        self.resets = 0

    def reset(self) -> None:
        self.resets += 1
        self.active = False

    def _plan(self, own) -> AvoidancePlan:  # noqa: ANN001
        if self.speed_mps is not None:
            wps = (Waypoint(north_m=own.north_m + 400.0, east_m=0.0, alt_m=100.0, speed_mps=self.speed_mps),)
            kind = Manoeuvre.SLOWER
        else:
            wps = (Waypoint(north_m=own.north_m + 400.0, east_m=-300.0, alt_m=100.0),
                   Waypoint(north_m=own.north_m + 1200.0, east_m=-300.0, alt_m=100.0))
            kind = Manoeuvre.LEFT
        return AvoidancePlan(manoeuvre=kind, waypoints=wps, rejoin_index=0, threat_ids=(0xA1B2C3,), t_cpa_s=40.0,
                             d_cpa_m=10.0, distance_to_first_m=400.0, time_to_first_s=20.0, rate_of_turn_rad_s=0.1,
                             manoeuvre_time_s=60.0, predicted_min_separation_m=400.0, feasible=True)

    def decide(self, *, now, own, tracks, route) -> Decision:  # noqa: ANN001
        if self.restore_at_s is not None and now >= self.restore_at_s:
            if self.active:
                self.active = False
                return Decision(action="restore", plan=None, threats=(), level=ThreatLevel.NONE)
            return Decision(action="none", plan=None, threats=(), level=ThreatLevel.NONE)
        if now >= self.avoid_at_s and not self.active and (self.fired == 0 or self.refire):
            self.fired += 1
            self.active = True
            return Decision(action="avoid", plan=self._plan(own), threats=(), level=ThreatLevel.CORRECTIVE)
        if self.active:
            return Decision(action="keep", plan=None, threats=(), level=ThreatLevel.CORRECTIVE)
        return Decision(action="none", plan=None, threats=(), level=ThreatLevel.NONE)
