"""Avoidance planning: the shared types and the strategy factory.

Strategies (``planner.strategy``):

- ``seed``: the paper's section IV as written (single most imminent threat, rules a-f,
  waypoints from eqs 7-10). The baseline every result is compared with.
- ``optimal`` (default): the project's multi-threat candidate search (see ``optimal.py``).
- ``none``: never avoids (paired comparisons).

Every planner is stateful but pure: ``decide(now=..., own=..., tracks=..., route=...)`` takes
the time in seconds and data, returns a :class:`Decision`; no I/O, no clock, no sleeps.
Frame: local NED metres about home (``Waypoint``/``OwnState`` carry ``alt_m`` up).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal, Protocol

from companion.core.model import Manoeuvre, OwnState, ThreatLevel, Waypoint

if TYPE_CHECKING:  # tracking.py is another engineer's module; only its type is needed here
    from companion.config import CompanionConfig
    from companion.core.tracking import TrackSet


@dataclass(frozen=True, kw_only=True)
class RouteContext:
    """The operator's remaining route in the local frame."""

    leg_start: Waypoint  # where the current leg started (last waypoint passed)
    waypoints: tuple[Waypoint, ...]  # remaining operator waypoints; [0] = the one being flown to


@dataclass(frozen=True, kw_only=True)
class ThreatInfo:
    """One conflicting track, for events / COLLISION messages / reports.

    Times are seconds from ``now``; distances metres. ``d_cpa_m`` is the 3-D miss distance at
    the closest point of approach if nobody manoeuvres; ``t_entry_s`` the predicted time to
    entering the (uncertainty-inflated) safety volume (``inf`` when it is not entered).
    """

    track_id: int
    is_radar: bool
    level: ThreatLevel
    t_cpa_s: float
    d_cpa_m: float
    horizontal_cpa_m: float
    vertical_cpa_m: float
    t_entry_s: float


@dataclass(frozen=True, kw_only=True)
class AvoidancePlan:
    """Avoidance waypoints to fly first, then resume the operator's route at ``rejoin_index``.

    ``t_cpa_s``/``d_cpa_m`` are of the primary threat, unmanoeuvred. ``distance_to_first_m`` and
    ``time_to_first_s`` are from the current position to ``waypoints[0]``;
    ``rate_of_turn_rad_s`` and ``manoeuvre_time_s`` are the paper's outputs (eqs 7-9).
    ``predicted_min_separation_m`` is along the chosen trajectory against every track (3-D,
    centre to centre, before inflation). ``feasible`` False: no candidate was clear; this is the
    best effort (maximises the minimum predicted separation).
    """

    manoeuvre: Manoeuvre
    waypoints: tuple[Waypoint, ...]
    rejoin_index: int
    threat_ids: tuple[int, ...]
    t_cpa_s: float
    d_cpa_m: float
    distance_to_first_m: float
    time_to_first_s: float
    rate_of_turn_rad_s: float
    manoeuvre_time_s: float
    predicted_min_separation_m: float
    feasible: bool


@dataclass(frozen=True, kw_only=True)
class Decision:
    """What to do this cycle.

    ``none``: nothing to do; ``avoid``: upload ``plan`` (new or changed); ``keep``: the current
    avoidance is still right, change nothing; ``restore``: the danger has passed, hand back the
    operator's route.
    """

    action: Literal["none", "avoid", "keep", "restore"]
    plan: AvoidancePlan | None
    threats: tuple[ThreatInfo, ...]
    level: ThreatLevel  # highest current level


class Planner(Protocol):
    """Stateful but pure: no I/O, no clock."""

    def decide(self, *, now: float, own: OwnState, tracks: "TrackSet", route: RouteContext) -> Decision: ...

    def reset(self) -> None:
        """Forget any active plan: the vehicle no longer flies it (the operator's plan changed,
        or an upload failed and the operator's mission was put back)."""
        ...


class NullPlanner:
    """Strategy ``none``: reports no threats and never avoids (the unprotected baseline)."""

    def reset(self) -> None:
        pass

    def decide(self, *, now: float, own: OwnState, tracks: "TrackSet", route: RouteContext) -> Decision:
        return Decision(action="none", plan=None, threats=(), level=ThreatLevel.NONE)


STRATEGIES = ("seed", "optimal", "none")


def make_planner(cfg: "CompanionConfig", strategy: str | None = None) -> Planner:
    """The planner for ``strategy`` (None: ``cfg.planner.strategy``): ``seed`` | ``optimal`` | ``none``."""
    name = cfg.planner.strategy if strategy is None else strategy
    if name == "none":
        return NullPlanner()
    if name == "seed":
        from companion.planner.seed import SeedPlanner

        return SeedPlanner(cfg)
    if name == "optimal":
        from companion.planner.optimal import OptimalPlanner

        return OptimalPlanner(cfg)
    raise ValueError(f"planner strategy must be one of {', '.join(STRATEGIES)}, got {name!r}")


__all__ = [
    "AvoidancePlan",
    "Decision",
    "NullPlanner",
    "Planner",
    "RouteContext",
    "STRATEGIES",
    "ThreatInfo",
    "make_planner",
]
