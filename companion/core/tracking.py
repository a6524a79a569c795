"""Traffic tracking: ADS-B and radar reports -> dead-reckoned tracks with uncertainty.

Pure core: every call takes ``now`` (seconds, the caller's clock); no I/O, no wall clock.

Model (one track per ``(sensor, id)``: ADS-B tracks are keyed by ICAO address, radar tracks by
obstacle id, and the two key spaces are kept apart so an ICAO and an obstacle id that happen to
be equal never merge):

- Position is stored at the time of its last accepted report, ``t_ref``; :meth:`Tracker.predict`
  dead-reckons every track to ``now`` with constant velocity (the paper: "in the absence of radar
  data predict the future position"), vectorised over ``(n, 3)`` arrays.
- An ADS-B track's position is **filtered with its reported velocity** (``tracking.adsb_position_gain``,
  :meth:`Tracker._adsb_position`; 1: each report's position as it stands): report noise is cut
  to sqrt(g / (2 - g)) of itself, and a reported velocity that disagrees with the positions
  restarts the filter (:data:`ADSB_BIAS_GATE_SIGMA`).
- Velocity comes from the report when ``velocity_valid`` (ADS-B), otherwise it is **estimated
  with an alpha-beta filter** over successive positions: initialised by the two-point difference
  at the second report, then ``x <- x_p + alpha r``, ``v <- v + (beta / dt) r`` with the residual
  ``r = z - x_p`` and the Benedict-Bordner gain ``beta = alpha^2 / (2 - alpha)``
  (``tracking.radar_alpha``). The first reports use the larger least-squares gains of their
  count instead (an expanding-memory start: through the 5th report the track is exactly the
  straight-line fit of its positions so far), until they fall to the steady ones (from the 7th
  report on at the default 0.5). Constant-velocity targets are tracked without lag.
- Stationary (velocity 0, no uncertainty growth): declared by the report, or observed. A
  position-only track is observed stationary after 3 updates while its alpha-beta speed is below
  ``stationary_speed_mps``; once it has :data:`STATIONARY_WINDOW_MIN` positions in its window
  (the last ``stationary_window_s``, at most :data:`STATIONARY_WINDOW_SAMPLES` evenly spaced
  positions), a **slope test** on each position the window takes decides instead
  (:func:`window_slope`); reports in between keep the decision.
  The alpha-beta velocity of a still obstacle carries about 0.2 sigma / T of noise per axis (about
  1 m/s in 3-D at 3 m and 1 Hz), which its predicted position turns into drift; a least-squares slope over N
  reports carries sigma sqrt(12 / (N (N^2 - 1))) / T (0.12 m/s at N = 20). The track is
  stationary when the slope is below ``stationary_speed_mps`` or not significant
  (chi-square of the slope against its noise below :data:`STATIONARY_ENTER_CHI2`, and only
  above :data:`STATIONARY_LEAVE_CHI2` does a stationary track move again, with the window's slope
  as its velocity). The noise is the window's own residual scatter per axis, capped at
  ``position_sigma_m`` (scatter beyond the report's uncertainty is motion, not noise). So a mover
  slower than about 2.8 x that slope noise (0.3 m/s at 3 m, 1.1 m/s at 10 m, N = 20) can be
  predicted still; its position still follows every report.
- Uncertainty (1-sigma, metres) at ``now``: ``sigma = sigma_ref + coast_sigma_growth_mps * age``
  where ``age = now - t_ref``; ``sigma_ref = position_sigma_m`` (doubled while a position-only
  track has no velocity estimate yet). Declared/observed stationary tracks do not grow.
  ``TrackSet.sigma_report_m`` is the uncertainty at the last report that the planner's manoeuvre
  trigger uses (it caps the growth: ``planner.alert_coast_cap_s``): ``sigma_ref``, except for a
  filtered ADS-B track, whose filter measures its own (``tracking.adsb_noise_prior_reports``):
  the report noise estimated from the filter's innovations, with ``position_sigma_m`` as a prior
  worth that many reports, times what the filter leaves of it, plus the lag a biased reported
  velocity leaves, at least ``tracking.adsb_sigma_floor_m`` (:func:`_adsb_measured_sigma`, once
  per :meth:`Tracker.predict` for the tracks that reported). Plans keep ``sigma_m``.
  A track is ``stale`` (coasting) once ``age > stale_after_s`` and dropped once
  ``age > drop_after_s``.
- Own echo: ADS-B reports with our ICAO (``tracking.own_icao``), or ADS-B reports co-located
  (``own_echo_distance_m``) and co-moving (``own_echo_speed_mps``) with the ownship, are ignored.
- Plausibility (each counted in :attr:`Tracker.counters`): non-finite numbers (``rejected_nan``);
  horizontal range from home above ``max_range_m`` or ``|alt| > max_abs_alt_m``
  (``rejected_range``); reported or first-estimated speed above ``max_speed_mps``
  (``rejected_speed``, also a second radar fix implying more than that); a position farther from the dead-reckoned track than
  ``jump_gate_m + 0.5 max_accel_mps2 dt^2 + 3 sigma`` (``rejected_jump``); reports older than the
  track (``rejected_old``) or more than ``future_tolerance_s`` ahead of ``now``
  (``rejected_time``). After ``jump_reinit_count`` consecutive jump rejections the track is
  re-initialised from the new report and flagged ``suspect`` (a spoof-like or re-used address:
  the planner still sees it, so a real aircraft is never silently lost).
- ``suspect`` (sticky for the life of the track), each with a reason (:data:`SUSPECT_REASONS`)
  queued as a :class:`SuspectEvent` for the caller's alerts (:meth:`Tracker.drain_suspect_events`):

  * ``teleport``: an ADS-B position outside the jump gate of its track. The report is not folded
    into the track (the track keeps following the positions consistent with it) but it is not
    thrown away either: it starts (or updates) a **shadow track** under the id
    ``icao | TWIN_BIT`` at the disagreeing position, flagged suspect, which the planner avoids
    like any other track. A real aircraft whose address a spoofer re-uses elsewhere is never
    lost, whichever of the two was heard first. After ``jump_reinit_count`` consecutive
    jumps the track itself is re-initialised at the new position and the shadow is merged away.
  * ``duplicate``: the track and its shadow both keep receiving consistent reports: one address
    in two places at once.
  * ``velocity``: an ADS-B report's velocity disagrees with its own position change by more
    than ``velocity_check_mps + 4.3 sigma / dt`` (position noise on two fixes, ~3 sigma).
  * ``popup``: a new ADS-B track that appears inside the safety volume (set with
    :meth:`Tracker.set_popup_volume`; off until then) although the tracker has been listening
    for at least ``drop_after_s`` (so any aircraft that close should have been heard
    approaching). Radar pop-ups are normal (short sensor range) and are not flagged.

  Suspect tracks are *not* removed from the picture: a false avoidance is cheaper than a
  collision. The policy (alert, do not ignore) is the caller's to announce.
- Duplicates: an ADS-B report for the same address within ``duplicate_window_s`` of the track's
  last report and within ``duplicate_distance_m`` of that report's position is one report heard twice (PX4 forwards injected ADS-B and re-emits it as
  its own): not folded in (``update`` returns False) and counted as ``duplicate_reports``,
  not as a rejection.
- Emitter type: each ADS-B track keeps the ``ADSB_EMITTER_TYPE`` of the latest report folded
  into it (a shadow track that of the report that started or moved it); radar tracks and
  reports without a type have ``-1``. The planner's rules of the air tell crewed traffic from
  drones and obstacles by it (:attr:`TrackSet.emitter_type`).
- Memory is bounded by ``max_tracks``: a new track beyond it evicts the track with the oldest
  report (``evicted``).

Storage is a set of preallocated arrays with a dense prefix ``[0, n)`` of live rows and a dict
``(is_radar, id) -> row``; removal swaps the last row in. ``predict`` has no per-track Python loop.
``update`` works on a Python copy of each row's numbers (write-behind: the changed rows reach the
arrays in one write when ``predict`` next runs), since numpy row access would cost more than the
rest of a report's fold; ``update_many`` folds a burst (tests/tracking/test_update_many.py checks
both against the sequential results and the arrays against the rows).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from companion.config import TrackingConfig
from companion.core.model import OwnState, TrafficReport

#: Defaults of ``tracking.future_tolerance_s`` and ``tracking.jump_reinit_count`` (the tracker
#: reads the config; these names stay for callers that document or test against the defaults).
FUTURE_TOLERANCE_S = 1.0
JUMP_REINIT_COUNT = 3
#: Updates needed before a slow track counts as an observed stationary obstacle.
STATIONARY_MIN_UPDATES = 3
#: Positions a track's window needs before the slope test replaces the alpha-beta speed test,
#: and the most it keeps: one every ``stationary_window_s / STATIONARY_WINDOW_SAMPLES`` seconds
#: (10 % early allowed for jitter), so the test costs the same at any report rate.
STATIONARY_WINDOW_MIN = 8
STATIONARY_WINDOW_SAMPLES = 20
#: Chi-square (3 degrees of freedom) limits of the slope test: a moving track becomes stationary
#: when its window's slope is not significant at 5 % (7.81), a stationary one moves again only
#: when the slope is significant at 0.1 % (16.27). The hysteresis keeps an obstacle from
#: flickering between the two; the first limit keeps a slow mover from being called still on a
#: window that merely fails to show its motion at 1 %.
STATIONARY_ENTER_CHI2 = 7.815
STATIONARY_LEAVE_CHI2 = 16.266
#: ``TrackSet.updates`` of a track whose reports are not counted (a hand-built TrackSet): taken
#: as settled. A position-only track's velocity rests on two positions until its third report.
MATURE_UPDATES = 1 << 30

#: Added to an ICAO address to key the shadow track of a disagreeing position (above the
#: 24-bit ICAO space and above anything a uint32 ``icao_address`` can carry).
TWIN_BIT = 1 << 40
#: Why a track is suspect (spoof-like); see the module docstring.
SUSPECT_REASONS = ("teleport", "duplicate", "velocity", "popup")
#: ``TrackSet.emitter_type`` of a radar track or of an ADS-B report without a (valid) type.
NO_EMITTER_TYPE = -1
#: Suspect events kept until drained (oldest dropped first): memory stays bounded under a flood.
MAX_SUSPECT_EVENTS = 256
#: A new row's placeholder values until _init_row fills it (never read).
_NO_FLOATS: list[float] = [0.0] * 10
_NO_INTS: list[int] = [0, 0, 0]
_isfinite = math.isfinite
_hypot, _sqrt, _dist = math.hypot, math.sqrt, math.dist

# An ADS-B track's filter restarts at the report when its mean innovation exceeds this many
# tracking.position_sigma_m (a reported velocity persistently off by more than about 3 m/s at
# the default gain and sigma; white noise of the assumed sigma alone: a 3-D mean of 0.57 sigma).
ADSB_BIAS_GATE_SIGMA = 1.5

COUNTER_NAMES = (
    "accepted",
    "created",
    "rejected_nan",
    "rejected_range",
    "rejected_speed",
    "rejected_jump",
    "rejected_old",
    "rejected_time",
    "duplicate_reports",
    "own_echo",
    "reinitialised",
    "suspect",
    "dropped",
    "evicted",
    "shadow_tracks",
    "shadow_updates",
    "suspect_teleport",
    "suspect_duplicate",
    "suspect_velocity",
    "suspect_popup",
)


def base_track_id(track_id: int) -> int:
    """The reported id of a track id from a :class:`TrackSet` (shadow tracks carry TWIN_BIT)."""
    return int(track_id) & (TWIN_BIT - 1)


def is_shadow_id(track_id: int) -> bool:
    return bool(int(track_id) & TWIN_BIT)


@dataclass(frozen=True, kw_only=True)
class SuspectEvent:
    """A track became suspect at ``t_s`` (report time). ``track_id`` is the reported id (ICAO),
    ``row_id`` the id under which the planner sees it (``track_id | TWIN_BIT`` for a shadow);
    position in the local frame, metres (altitude up)."""

    t_s: float
    track_id: int
    row_id: int
    is_radar: bool
    reason: str
    north_m: float
    east_m: float
    alt_m: float


@dataclass(frozen=True, kw_only=True)
class TrackSet:
    """All live tracks predicted to ``t_s``. Every array has length ``n`` along axis 0.

    ``pos_ned`` (n, 3) metres in the local NED frame (down = -altitude), dead-reckoned to ``t_s``;
    ``vel_ned`` (n, 3) m/s; ``sigma_m`` (n,) 1-sigma position uncertainty at ``t_s``;
    ``age_s`` (n,) seconds since the last accepted report; ``emitter_type`` (n,) int16, the
    ``ADSB_EMITTER_TYPE`` (0..255 as MAVLink carries it) of the latest report folded into an
    ADS-B track, ``-1`` for radar tracks and reports without one (omitted by a caller: all
    ``-1``); ``updates`` (n,) int64, the reports folded into the track since it was (re)started
    (omitted by a caller: :data:`MATURE_UPDATES`, "settled"); ``sigma_report_m`` (n,) the 1-sigma
    uncertainty of the track's position at its last accepted report: for a filtered ADS-B track
    the measured one (``tracking.adsb_noise_prior_reports``, :func:`_adsb_measured_sigma`),
    otherwise ``sigma_m`` without the coasting growth since (omitted by a caller: ``sigma_m``).
    The arrays are copies: the caller may keep them.
    """

    t_s: float
    ids: NDArray[np.int64]
    is_radar: NDArray[np.bool_]
    pos_ned: NDArray[np.float64]
    vel_ned: NDArray[np.float64]
    sigma_m: NDArray[np.float64]
    stale: NDArray[np.bool_]
    stationary: NDArray[np.bool_]
    suspect: NDArray[np.bool_]
    age_s: NDArray[np.float64]
    # Optional so that callers which build a TrackSet by hand (tests, benchmarks) need not know
    # about it; __post_init__ makes it an (n,) array of -1 ("not reported").
    emitter_type: NDArray[np.int16] | None = None
    updates: NDArray[np.int64] | None = None
    sigma_report_m: NDArray[np.float64] | None = None

    def __post_init__(self) -> None:
        if self.sigma_report_m is None:
            object.__setattr__(self, "sigma_report_m", np.asarray(self.sigma_m, dtype=np.float64).copy())
        if self.emitter_type is None:
            object.__setattr__(self, "emitter_type", np.full(self.ids.shape[0], NO_EMITTER_TYPE, dtype=np.int16))
        if self.updates is None:
            object.__setattr__(self, "updates", np.full(self.ids.shape[0], MATURE_UPDATES, dtype=np.int64))

    @staticmethod
    def empty(t_s: float) -> "TrackSet":
        return TrackSet(
            t_s=t_s,
            ids=np.zeros(0, dtype=np.int64),
            is_radar=np.zeros(0, dtype=bool),
            pos_ned=np.zeros((0, 3)),
            vel_ned=np.zeros((0, 3)),
            sigma_m=np.zeros(0),
            stale=np.zeros(0, dtype=bool),
            stationary=np.zeros(0, dtype=bool),
            suspect=np.zeros(0, dtype=bool),
            age_s=np.zeros(0),
            emitter_type=np.zeros(0, dtype=np.int16),
            updates=np.zeros(0, dtype=np.int64),
        )

    def __len__(self) -> int:
        return int(self.ids.shape[0])

    def index_of(self, track_id: int, *, is_radar: bool | None = None) -> int | None:
        """Row of ``track_id`` (optionally of one sensor kind), or None."""
        mask = self.ids == track_id
        if is_radar is not None:
            mask &= self.is_radar == is_radar
        rows = np.flatnonzero(mask)
        return int(rows[0]) if rows.size else None


class Tracker:
    """Stateful but pure track table. See the module docstring for the model."""

    def __init__(self, cfg: TrackingConfig) -> None:
        self.cfg = cfg
        self.counters: dict[str, int] = {name: 0 for name in COUNTER_NAMES}
        self._beta = cfg.radar_alpha**2 / (2.0 - cfg.radar_alpha)
        self._n = 0
        self._rows: dict[tuple[bool, int], int] = {}
        # The rows' floats and ints as Python lists (the truth for update(); see "storage").
        self._fr: list[list[float]] = []
        self._ir: list[list[int]] = []
        self._sr: list[bool] = []  # stationary, mirrored (the array is written at once)
        self._er: list[int] = []  # emitter type, mirrored (the array is written only on a change)
        self._dirty: set[int] = set()  # rows whose _f/_i array rows lag _fr/_ir
        self._alloc(min(64, cfg.max_tracks))
        # (is_radar, id) -> the last positions (t, north, east, down) of a position-only track
        self._win: dict[tuple[bool, int], deque[tuple[float, float, float, float]]] = {}
        # (False, icao) -> the filter state of an ADS-B track whose position is filtered
        # (tracking.adsb_position_gain < 1): [mean innovation north, east, down (m), reports in
        # the filter, the sums of the squared innovations horizontal (both axes) and vertical
        # (m^2), innovations summed]
        self._adsb: dict[tuple[bool, int], list[float]] = {}
        # per row: its _adsb state (the same list) or None; _sync measures the trigger's
        # uncertainty (_MEAS) from it once per predict rather than once per report
        self._st: list[list[float] | None] = []
        self._shadow_born: dict[int, float] = {}  # shadow id -> report time it was created
        self._duplicate_flagged: set[int] = set()  # shadow ids already reported as duplicates
        self._listening_since: float | None = None  # first report time since the last reset
        self._popup: tuple[float, float, bool] | None = None  # (radius, half height, sphere)
        self.suspect_events: deque[SuspectEvent] = deque(maxlen=MAX_SUSPECT_EVENTS)

    # ---------------------------------------------------------------- storage
    # One float matrix per track row with named column views for the vectorised predict():
    # _MEAS: the uncertainty at the last report the manoeuvre trigger uses (TrackSet.sigma_report_m).
    _POS, _VEL, _T, _SIG, _GROW, _MEAS = slice(0, 3), slice(3, 6), 6, 7, 8, 9
    # One int matrix: velocity known (0/1), accepted updates, consecutive jump rejections.
    _KNOWN, _UPD, _JUMPS = 0, 1, 2
    # Write-behind: update() reads and writes a row's floats and ints as Python lists (_fr,
    # _ir), since one numpy row read or write costs about a microsecond, most of a report's
    # budget in an ADS-B flood; the rows it changed are copied into _f/_i (one fancy-index
    # write) by _sync() before anything reads the arrays (predict, growth). The ids, sensor,
    # stationary and suspect arrays are written at once (rarely: new rows, state changes).

    def _alloc(self, cap: int) -> None:
        f = np.zeros((cap, 10), dtype=np.float64)
        i = np.zeros((cap, 3), dtype=np.int64)
        ids = np.zeros(cap, dtype=np.int64)
        radar = np.zeros(cap, dtype=bool)
        stationary = np.zeros(cap, dtype=bool)
        suspect = np.zeros(cap, dtype=bool)
        emitter = np.full(cap, NO_EMITTER_TYPE, dtype=np.int16)
        if hasattr(self, "_f"):
            n = self._n
            f[:n], i[:n], ids[:n] = self._f[:n], self._i[:n], self._ids[:n]
            radar[:n], stationary[:n], suspect[:n] = self._radar[:n], self._stationary[:n], self._suspect[:n]
            emitter[:n] = self._emitter[:n]
        self._f, self._i, self._ids, self._radar = f, i, ids, radar
        self._stationary, self._suspect, self._emitter = stationary, suspect, emitter
        self._cap = cap

    _FIELDS = ("_ids", "_radar", "_stationary", "_suspect", "_emitter")  # copied on removal (_f/_i: via _fr/_ir)

    def _sync(self) -> None:
        """Copy the rows update() changed into the float and int arrays."""
        dirty = self._dirty
        if not dirty:
            return
        rows = list(dirty)
        fr, ir = self._fr, self._ir
        prior = self.cfg.adsb_noise_prior_reports
        if prior is not None and self.cfg.adsb_position_gain < 1.0:
            cfg, st_rows = self.cfg, self._st
            for r in rows:
                st = st_rows[r]
                if st is not None:
                    fr[r][self._MEAS] = _adsb_measured_sigma(st, cfg.adsb_position_gain, prior, cfg.position_sigma_m,
                                                             cfg.adsb_sigma_floor_m)
        self._f[rows] = [fr[r] for r in rows]
        self._i[rows] = [ir[r] for r in rows]
        dirty.clear()

    def _remove_row(self, row: int) -> None:
        last = self._n - 1
        key = (bool(self._radar[row]), int(self._ids[row]))
        del self._rows[key]
        self._win.pop(key, None)
        self._adsb.pop(key, None)
        if key[1] & TWIN_BIT:
            self._shadow_born.pop(key[1], None)
            self._duplicate_flagged.discard(key[1])
        if row != last:
            for name in self._FIELDS:
                arr = getattr(self, name)
                arr[row] = arr[last]
            self._fr[row], self._ir[row], self._sr[row] = self._fr[last], self._ir[last], self._sr[last]
            self._er[row], self._st[row] = self._er[last], self._st[last]
            self._dirty.add(row)
            self._rows[(bool(self._radar[row]), int(self._ids[row]))] = row
        self._fr.pop()
        self._ir.pop()
        self._sr.pop()
        self._er.pop()
        self._st.pop()
        self._dirty.discard(last)
        self._n = last

    def _new_row(self, key: tuple[bool, int]) -> int:
        if self._n >= self.cfg.max_tracks:
            self._sync()  # the rows changed since the last sync (usually a few): then the times are current
            oldest = int(np.argmin(self._f[: self._n, self._T]))
            self._remove_row(oldest)
            self.counters["evicted"] += 1
        if self._n >= self._cap:
            self._alloc(min(self.cfg.max_tracks, 2 * self._cap))
        row = self._n
        self._n += 1
        self._rows[key] = row
        # Placeholders: the caller initialises the row (_init_row) at once.
        self._fr.append(_NO_FLOATS)
        self._ir.append(_NO_INTS)
        self._sr.append(False)
        self._er.append(NO_EMITTER_TYPE)
        self._st.append(None)
        return row

    def __len__(self) -> int:
        return self._n

    def reset(self) -> None:
        """Forget every track (counters are kept) and start listening afresh (no pop-up
        judgement until ``drop_after_s`` of reports have been heard again)."""
        self._n = 0
        self._rows.clear()
        self._fr.clear()
        self._ir.clear()
        self._sr.clear()
        self._er.clear()
        self._st.clear()
        self._dirty.clear()
        self._win.clear()
        self._adsb.clear()
        self._shadow_born.clear()
        self._duplicate_flagged.clear()
        self._listening_since = None

    def set_popup_volume(self, radius_m: float, half_height_m: float, *, sphere: bool) -> None:
        """Enable ``popup`` suspicion: a new ADS-B track inside this volume about the ownship
        (sphere of ``radius_m``, or cylinder of ``radius_m`` and ``half_height_m``)."""
        self._popup = (float(radius_m), float(half_height_m), bool(sphere))

    def restart_listening(self) -> None:
        """After a gap in reception (link loss): new tracks are not judged as pop-ups until
        ``drop_after_s`` of reports have been heard again."""
        self._listening_since = None

    def drain_suspect_events(self) -> list[SuspectEvent]:
        """The suspect events since the last call, oldest first (at most MAX_SUSPECT_EVENTS)."""
        out = list(self.suspect_events)
        self.suspect_events.clear()
        return out

    # ---------------------------------------------------------------- update
    def update(self, report: TrafficReport, now: float, own: OwnState | None = None) -> bool:
        """Fold one report received at ``now`` into the table. Returns True if accepted.

        ``own`` (optional) enables co-located/co-moving own-echo rejection for ADS-B reports.
        """
        cfg = self.cfg
        c = self.counters
        t = float(report.t_s)
        n_, e_, a_ = float(report.north_m), float(report.east_m), float(report.alt_m)
        vn, ve, vu = float(report.v_north_mps), float(report.v_east_mps), float(report.v_up_mps)
        declared_static = bool(report.stationary)
        vel_valid = bool(report.velocity_valid) and not declared_static
        # A finite sum means finite terms (NaN and inf propagate): the term-by-term check runs
        # only when the sum is not (a NaN somewhere, or an overflow of huge values).
        if not _isfinite(t + n_ + e_ + a_) and not (_isfinite(t) and _isfinite(n_) and _isfinite(e_)
                                                     and _isfinite(a_)) or (
            vel_valid and not _isfinite(vn + ve + vu) and not (_isfinite(vn) and _isfinite(ve) and _isfinite(vu))
        ):
            c["rejected_nan"] += 1
            return False
        if _hypot(n_, e_) > cfg.max_range_m or abs(a_) > cfg.max_abs_alt_m:
            c["rejected_range"] += 1
            return False
        if not vel_valid:
            vn = ve = vu = 0.0
        elif _sqrt(vn * vn + ve * ve + vu * vu) > cfg.max_speed_mps:
            c["rejected_speed"] += 1
            return False
        if t > now + cfg.future_tolerance_s:
            c["rejected_time"] += 1
            return False
        is_radar = report.source == "radar"
        # ADSB_EMITTER_TYPE is a uint8 on the wire; anything else (radar: None) is "not reported"
        emitter = report.emitter_type
        if is_radar or emitter is None or not 0 <= emitter <= 255:
            emitter = NO_EMITTER_TYPE
        if not is_radar:
            if cfg.own_icao is not None and int(report.track_id) == cfg.own_icao:
                c["own_echo"] += 1
                return False
            if own is not None and vel_valid and self._is_own_echo(t, n_, e_, a_, vn, ve, vu, own):
                c["own_echo"] += 1
                return False

        if self._listening_since is None:
            self._listening_since = now
        tid = int(report.track_id)
        key = (is_radar, tid)
        row = self._rows.get(key)
        if row is not None and vel_valid and not is_radar and not tid & TWIN_BIT:
            # The flood case (an ADS-B report with a velocity for a track we have): _fold's path
            # for it, inlined: the same expressions in the same order (so the same floats, the
            # same counters and events), without building the report's vectors and a call.
            # Anything else on this path (a duplicate aside) goes to _fold, before any state
            # has changed. tests/tracking/test_update_many.py and test_tracking.py cover it.
            f = self._fr[row]
            x0, x1, x2, v0, v1, v2, t_ref, sig, grow, _ = f
            dt = t - t_ref
            za = -a_
            if 0.0 <= dt <= cfg.duplicate_window_s and _dist((n_, e_, za), (x0, x1, x2)) <= cfg.duplicate_distance_m:
                c["duplicate_reports"] += 1  # one report heard twice: see _fold
                return False
            ir = self._ir[row]
            if ir[0] and 0.0 < dt <= cfg.drop_after_s:
                sigma = sig + grow * dt
                gate = cfg.jump_gate_m + 0.5 * cfg.max_accel_mps2 * dt * dt + 3.0 * sigma
                r0 = n_ - (x0 + v0 * dt)
                r1 = e_ - (x1 + v1 * dt)
                r2 = za - (x2 + v2 * dt)
                if _sqrt(r0 * r0 + r1 * r1 + r2 * r2) <= gate:
                    vd = -vu
                    if dt >= 0.2:
                        dvn = (n_ - x0) / dt - 0.5 * (vn + v0)
                        dve = (e_ - x1) / dt - 0.5 * (ve + v1)
                        dvd = (za - x2) / dt - 0.5 * (vd + v2)
                        if _sqrt(dvn * dvn + dve * dve + dvd * dvd) > cfg.velocity_check_mps + 4.3 * cfg.position_sigma_m / dt:
                            self._mark_suspect(row, "velocity")
                    updates = ir[1] + 1
                    g = cfg.adsb_position_gain
                    if g < 1.0:
                        # _adsb_position inlined (the flood path): the same expressions in order
                        h = 0.5 * dt
                        pn = x0 + h * (v0 + vn)
                        pe = x1 + h * (v1 + ve)
                        pd = x2 + h * (v2 + vd)
                        rn, re_, rd = n_ - pn, e_ - pe, za - pd
                        st = self._adsb.get(key)
                        if st is None:
                            st = self._adsb[key] = [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0]
                            self._st[row] = st  # _MEAS is measured from it at _sync
                        k = st[3] + 1.0
                        if 1.0 / k > g:
                            g = 1.0 / k
                        mn = st[0] + g * (rn - st[0])
                        me = st[1] + g * (re_ - st[1])
                        md = st[2] + g * (rd - st[2])
                        st[4] += rn * rn + re_ * re_
                        st[5] += rd * rd
                        st[6] += 1.0
                        bias_gate = ADSB_BIAS_GATE_SIGMA * cfg.position_sigma_m
                        if mn * mn + me * me + md * md > bias_gate * bias_gate:
                            st[0] = st[1] = st[2] = 0.0
                            st[3] = 1.0
                        else:
                            st[0], st[1], st[2], st[3] = mn, me, md, k
                            n_, e_, za = pn + g * rn, pe + g * re_, pd + g * rd
                    if updates >= STATIONARY_MIN_UPDATES and _sqrt(vn * vn + ve * ve + vd * vd) < cfg.stationary_speed_mps:
                        self._fr[row] = [n_, e_, za, 0.0, 0.0, 0.0, t, cfg.position_sigma_m, 0.0, cfg.position_sigma_m]
                        stationary = True
                    else:
                        self._fr[row] = [n_, e_, za, vn, ve, vd, t, cfg.position_sigma_m, cfg.coast_sigma_growth_mps,
                                         cfg.position_sigma_m]  # _MEAS: measured at _sync when filtered
                        stationary = False
                    self._ir[row] = [1, updates, 0]
                    self._dirty.add(row)
                    if stationary != self._sr[row]:
                        self._sr[row] = stationary
                        self._stationary[row] = stationary
                    if emitter != self._er[row]:
                        self._er[row] = emitter
                        self._emitter[row] = emitter
                    c["accepted"] += 1
                    return True
        z = (n_, e_, -a_)
        v_rep = (vn, ve, -vu)
        if row is None:
            row = self._new_row(key)
            self._init_row(row, key, t, z, v_rep, vel_valid, declared_static, emitter)
            c["created"] += 1
            c["accepted"] += 1
            if not is_radar and own is not None and self._is_popup(t, z, own, now):
                self._mark_suspect(row, "popup")
            return True
        return self._fold(row, key, t, z, v_rep, vel_valid, declared_static, emitter)

    def update_many(self, reports: Iterable[TrafficReport], now: float, own: OwnState | None = None) -> list[bool]:
        """Fold a burst of reports all received at ``now`` (one datagram's or one read's worth),
        in order; returns each one's :meth:`update` result. The table, counters and suspect
        events afterwards are exactly those of calling :meth:`update` on each in turn, because
        that is what it does: the batching win is in the storage, not in a second fold. The
        numpy arrays are brought up to date once for the whole burst (one fancy-index write at
        the next :meth:`predict`) instead of two row writes per report, and a caller hands over
        a burst with one call."""
        update = self.update
        return [update(r, now, own) for r in reports]

    def _fold(
        self,
        row: int,
        key: tuple[bool, int],
        t: float,
        z: tuple[float, float, float],
        v_rep: tuple[float, float, float],
        vel_valid: bool,
        declared_static: bool,
        emitter: int,
    ) -> bool:
        """Fold a checked report into existing ``row``. Returns True if the track took it.
        ``emitter``: the report's emitter type (:data:`NO_EMITTER_TYPE` if none), kept when the
        report is taken."""
        cfg = self.cfg
        c = self.counters
        is_radar = key[0]
        shadow = bool(key[1] & TWIN_BIT)

        f = self._fr[row]
        known_i, updates, jumps = self._ir[row]
        dt = t - f[6]
        if not is_radar and not shadow and 0.0 <= dt <= cfg.duplicate_window_s \
                and math.dist(z, f[0:3]) <= cfg.duplicate_distance_m:
            # One report heard twice (PX4 forwards the injected original and re-emits it as its
            # own): the same address at the same place. Not news: not folded in (a second fix
            # a few ms later would fake a velocity), counted apart from the real rejections.
            c["duplicate_reports"] += 1
            return False
        if dt <= 0.0:
            # Same-time duplicates (two sensors, a resend) or out-of-order reports carry no news,
            # unless the same address is somewhere else entirely (then it goes to the shadow).
            # A report reaches a shadow only through its primary, which has counted it already:
            # counting it again here would count one report twice.
            if not shadow:
                c["rejected_old"] += 1
            if not is_radar and not shadow and dt == 0.0:
                far = math.dist(z, f[0:3]) > cfg.jump_gate_m + 3.0 * f[7]
                if far:
                    self._to_shadow(key, t, z, v_rep, vel_valid, declared_static, emitter)
            return False

        if dt > cfg.drop_after_s:
            # Not heard for longer than a track lives (e.g. while the link was down): that track
            # is dead even if no predict() has removed it yet; this report starts a new one.
            self._init_row(row, key, t, z, v_rep, vel_valid, declared_static, emitter)
            c["dropped"] += 1
            c["created"] += 1
            if shadow:
                self._suspect[row] = True  # a shadow is suspect by construction
            else:
                c["accepted"] += 1
            return True

        x = f[0:3]
        v = f[3:6]
        vel_known = bool(known_i)
        if vel_known:
            xp = [x[0] + v[0] * dt, x[1] + v[1] * dt, x[2] + v[2] * dt]
            sigma = f[7] + f[8] * dt
            gate = cfg.jump_gate_m + 0.5 * cfg.max_accel_mps2 * dt * dt + 3.0 * sigma
        else:
            # Second fix of a position-only track: the implied speed must be possible.
            xp = x
            gate = cfg.max_speed_mps * dt + 3.0 * f[7]
        r = [z[0] - xp[0], z[1] - xp[1], z[2] - xp[2]]
        miss = math.sqrt(r[0] * r[0] + r[1] * r[1] + r[2] * r[2])
        if miss > gate:
            if shadow:
                # A shadow follows the latest disagreeing position, whatever it is.
                self._init_row(row, key, t, z, v_rep, vel_valid, declared_static, emitter)
                self._suspect[row] = True
                c["shadow_updates"] += 1
                self._check_duplicate(key[1], t)
                return True
            jumps += 1
            if jumps < cfg.jump_reinit_count:
                self._ir[row] = [known_i, updates, jumps]
                self._dirty.add(row)
                c["rejected_jump" if vel_known else "rejected_speed"] += 1
                if not is_radar and vel_known:
                    self._to_shadow(key, t, z, v_rep, vel_valid, declared_static, emitter)
                return False
            # Persistently elsewhere: believe the new position, but mark the track.
            self._init_row(row, key, t, z, v_rep, vel_valid, declared_static, emitter)
            self._mark_suspect(row, "teleport")
            c["reinitialised"] += 1
            c["accepted"] += 1
            twin = self._rows.get((False, key[1] | TWIN_BIT)) if not is_radar else None
            if twin is not None:
                self._remove_row(twin)  # the track has moved to where its shadow was
            return True

        filtered = False
        if vel_valid:
            if dt >= 0.2:
                mv = v if vel_known else v_rep
                dvn = (z[0] - x[0]) / dt - 0.5 * (v_rep[0] + mv[0])
                dve = (z[1] - x[1]) / dt - 0.5 * (v_rep[1] + mv[1])
                dvd = (z[2] - x[2]) / dt - 0.5 * (v_rep[2] + mv[2])
                if math.sqrt(dvn * dvn + dve * dve + dvd * dvd) > cfg.velocity_check_mps + 4.3 * cfg.position_sigma_m / dt:
                    self._mark_suspect(row, "velocity")
            if vel_known and cfg.adsb_position_gain < 1.0 and not is_radar:
                new_x = self._adsb_position(key, dt, f, z[0], z[1], z[2], v_rep[0], v_rep[1], v_rep[2])
                self._st[row] = self._adsb[key]  # _MEAS is measured from it at _sync
                filtered = True
            else:
                new_x = z
            new_v = v_rep
        elif declared_static:
            new_x, new_v = z, (0.0, 0.0, 0.0)
        elif not vel_known:
            new_x = z
            new_v = ((z[0] - x[0]) / dt, (z[1] - x[1]) / dt, (z[2] - x[2]) / dt)
        else:
            # Expanding-memory start: the k-th position's gains are the least-squares line's
            # (alpha_k = 2 (2k - 1) / (k (k + 1)), beta_k = 6 / (k (k + 1)); k = 2 is the two-point
            # difference above) until they fall to the steady gains, so a young track's velocity
            # is the straight-line fit of its positions so far instead of a two-point difference
            # that the steady beta would take 8-10 reports to forget.
            nk = updates + 1
            a = max(cfg.radar_alpha, 2.0 * (2 * nk - 1) / (nk * (nk + 1)))
            k = max(self._beta, 6.0 / (nk * (nk + 1))) / dt
            new_x = (xp[0] + a * r[0], xp[1] + a * r[1], xp[2] + a * r[2])
            new_v = (v[0] + k * r[0], v[1] + k * r[1], v[2] + k * r[2])

        if not filtered:
            st = self._adsb.get(key)
            if st is not None:
                # a position not from the filter (a report without velocity): the filter restarts
                # from it, and the measured uncertainty is the report's own (_adsb_measured_sigma)
                st[0] = st[1] = st[2] = 0.0
                st[3] = 1.0
        updates += 1
        window = None if vel_valid or declared_static else self._win.get(key)
        sampled = False
        if window is not None and t - window[-1][0] >= 0.9 * cfg.stationary_window_s / STATIONARY_WINDOW_SAMPLES:
            window.append((t, z[0], z[1], z[2]))
            while t - window[0][0] > cfg.stationary_window_s:
                window.popleft()
            sampled = True
        if declared_static:
            stationary = True
        elif window is not None and len(window) >= STATIONARY_WINDOW_MIN:
            was_stationary = self._sr[row]
            stationary = was_stationary  # between the window's positions: the last test's answer
            if sampled:
                v_ls, chi2 = window_slope(window, cfg.position_sigma_m)
                limit = STATIONARY_LEAVE_CHI2 if was_stationary else STATIONARY_ENTER_CHI2
                stationary = math.hypot(*v_ls) < cfg.stationary_speed_mps or chi2 <= limit
                if was_stationary and not stationary:
                    # a still track's alpha-beta velocity restarts from 0 each report: the
                    # window's slope is the estimate of the motion that made it significant
                    new_v = v_ls
        else:
            speed = math.sqrt(new_v[0] * new_v[0] + new_v[1] * new_v[1] + new_v[2] * new_v[2])
            stationary = updates >= STATIONARY_MIN_UPDATES and speed < cfg.stationary_speed_mps
        if stationary:
            out_v: tuple[float, ...] = (0.0, 0.0, 0.0)
            growth = 0.0
        else:
            out_v = new_v
            growth = cfg.coast_sigma_growth_mps
        self._fr[row] = [*new_x, *out_v, t, cfg.position_sigma_m, growth, cfg.position_sigma_m]
        self._ir[row] = [1, updates, 0]
        self._dirty.add(row)
        if stationary != self._sr[row]:
            self._sr[row] = stationary
            self._stationary[row] = stationary
        if emitter != self._er[row]:  # rare (a type changes mid-flight): no array write per report
            self._er[row] = emitter
            self._emitter[row] = emitter
        if shadow:
            c["shadow_updates"] += 1
            self._check_duplicate(key[1], t)
            return True
        c["accepted"] += 1
        return True

    def _adsb_position(self, key: tuple[bool, int], dt: float, f: list[float], zn: float, ze: float, zd: float,
                       vn: float, ve: float, vd: float) -> tuple[float, float, float]:
        """The filtered position (NED, m) of ADS-B track ``key`` (row floats ``f``: position and
        velocity at its last report, ``dt`` s ago) given a report at ``(zn, ze, zd)`` with reported
        velocity ``(vn, ve, vd)`` m/s. The filter state it keeps also measures the position's
        uncertainty, which :meth:`_sync` reads (``TrackSet.sigma_report_m``).

        Predicted with the mean of the two reported velocities (exact for a constant turn rate to
        second order), then corrected by gain ``g`` = max(``adsb_position_gain``, 1/k) for the k-th
        report in the filter: the mean of the reports brought to now while k is small. Against
        white report noise of sigma per axis the steady filter leaves sigma sqrt(g / (2 - g))
        (0.33 sigma at g = 0.2). A reported velocity that is off by b m/s makes the filter lag by
        (1 - g) / g b dt (4 b at 0.2) and its innovations average b dt / g; when that mean (over
        the filter's own memory) exceeds :data:`ADSB_BIAS_GATE_SIGMA` position sigmas the filter
        restarts at the report, so the lag it can hold stays under 2 sigma (at the defaults: 4 m
        at b = 1 m/s, 12 m at 3, at most 20 m, at 7-10 m/s; a velocity that wrong already puts the
        prediction b t off at t s ahead).

        The state also sums the squared innovations, from which :func:`_adsb_measured_sigma`
        measures the position's uncertainty. The flood path in :meth:`update` inlines this: the
        same expressions in the same order."""
        h = 0.5 * dt
        pn = f[0] + h * (f[3] + vn)
        pe = f[1] + h * (f[4] + ve)
        pd = f[2] + h * (f[5] + vd)
        rn, re, rd = zn - pn, ze - pe, zd - pd
        st = self._adsb.get(key)
        if st is None:
            st = self._adsb[key] = [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0]
        k = st[3] + 1.0
        g = max(self.cfg.adsb_position_gain, 1.0 / k)
        mn = st[0] + g * (rn - st[0])
        me = st[1] + g * (re - st[1])
        md = st[2] + g * (rd - st[2])
        st[4] += rn * rn + re * re
        st[5] += rd * rd
        st[6] += 1.0
        gate = ADSB_BIAS_GATE_SIGMA * self.cfg.position_sigma_m
        if mn * mn + me * me + md * md > gate * gate:
            st[0] = st[1] = st[2] = 0.0
            st[3] = 1.0
            return zn, ze, zd
        st[0], st[1], st[2], st[3] = mn, me, md, k
        return pn + g * rn, pe + g * re, pd + g * rd

    def _to_shadow(
        self,
        key: tuple[bool, int],
        t: float,
        z: tuple[float, float, float],
        v_rep: tuple[float, float, float],
        vel_valid: bool,
        declared_static: bool,
        emitter: int,
    ) -> None:
        """A report its ADS-B track rejected as a jump: fold it into (or start) its shadow."""
        tkey = (False, key[1] | TWIN_BIT)
        trow = self._rows.get(tkey)
        if trow is not None:
            self._fold(trow, tkey, t, z, v_rep, vel_valid, declared_static, emitter)
            return
        trow = self._new_row(tkey)  # may evict the oldest track, possibly the primary itself
        self._init_row(trow, tkey, t, z, v_rep, vel_valid, declared_static, emitter)
        self._shadow_born[tkey[1]] = t
        self.counters["shadow_tracks"] += 1
        self._mark_suspect(trow, "teleport", count=False)

    def _check_duplicate(self, shadow_id: int, t: float) -> None:
        """Shadow and track both updated since the shadow was born: one address, two places."""
        if shadow_id in self._duplicate_flagged:
            return
        prow = self._rows.get((False, shadow_id & (TWIN_BIT - 1)))
        born = self._shadow_born.get(shadow_id)
        if prow is None or born is None or self._fr[prow][6] <= born:
            return
        self._duplicate_flagged.add(shadow_id)
        srow = self._rows[(False, shadow_id)]
        self._emit_suspect(srow, "duplicate", t)

    def _init_row(
        self,
        row: int,
        key: tuple[bool, int],
        t: float,
        z: tuple[float, float, float],
        v_rep: tuple[float, float, float],
        vel_valid: bool,
        stationary: bool,
        emitter: int,
    ) -> None:
        cfg = self.cfg
        known = vel_valid or stationary
        v = v_rep if vel_valid else (0.0, 0.0, 0.0)
        # No velocity yet: the position is all we know, so widen the uncertainty.
        sigma = cfg.position_sigma_m * (1.0 if known else 2.0)
        growth = 0.0 if stationary else cfg.coast_sigma_growth_mps
        self._fr[row] = [*z, *v, t, sigma, growth, sigma]
        self._ir[row] = [1 if known else 0, 1, 0]
        self._adsb.pop(key, None)
        self._st[row] = None
        if known or not cfg.stationary_window_s:
            self._win.pop(key, None)
        else:
            self._win[key] = deque([(t, z[0], z[1], z[2])], maxlen=STATIONARY_WINDOW_SAMPLES)
        self._dirty.add(row)
        self._ids[row] = key[1]
        self._radar[row] = key[0]
        self._sr[row] = stationary
        self._stationary[row] = stationary
        self._suspect[row] = False
        self._er[row] = emitter
        self._emitter[row] = emitter

    def _mark_suspect(self, row: int, reason: str, *, count: bool = True) -> None:
        """Flag ``row`` suspect for ``reason`` (first time only). ``count``: the ``suspect``
        counter counts tracks, not shadows (which are suspect by construction)."""
        if not self._suspect[row]:
            self._suspect[row] = True
            if count:
                self.counters["suspect"] += 1
            self._emit_suspect(row, reason, float(self._fr[row][6]))

    def _emit_suspect(self, row: int, reason: str, t: float) -> None:
        self.counters[f"suspect_{reason}"] += 1
        f = self._fr[row]
        rid = int(self._ids[row])
        self.suspect_events.append(SuspectEvent(
            t_s=t, track_id=rid & (TWIN_BIT - 1), row_id=rid, is_radar=bool(self._radar[row]), reason=reason,
            north_m=float(f[0]), east_m=float(f[1]), alt_m=-float(f[2])))

    def _is_popup(self, t: float, z: tuple[float, float, float], own: OwnState, now: float) -> bool:
        """New ADS-B track inside the pop-up volume while we have been listening long enough."""
        if self._popup is None or self._listening_since is None:
            return False
        if now - self._listening_since < self.cfg.drop_after_s:
            return False
        radius, half_h, sphere = self._popup
        dt = t - own.t_s
        dn = z[0] - (own.north_m + own.v_north_mps * dt)
        de = z[1] - (own.east_m + own.v_east_mps * dt)
        du = -z[2] - (own.alt_m + own.v_up_mps * dt)
        if sphere:
            return dn * dn + de * de + du * du < radius * radius
        return dn * dn + de * de < radius * radius and abs(du) < half_h

    def _is_own_echo(
        self, t: float, n_: float, e_: float, a_: float, vn: float, ve: float, vu: float, own: OwnState
    ) -> bool:
        """Co-located and co-moving with the ownship (dead-reckoned to the report time). Needs a
        reported velocity: co-moving cannot be judged from one position."""
        dt = t - own.t_s
        dn = n_ - (own.north_m + own.v_north_mps * dt)
        de = e_ - (own.east_m + own.v_east_mps * dt)
        da = a_ - (own.alt_m + own.v_up_mps * dt)
        if math.sqrt(dn * dn + de * de + da * da) > self.cfg.own_echo_distance_m:
            return False
        dvn, dve, dvu = vn - own.v_north_mps, ve - own.v_east_mps, vu - own.v_up_mps
        return math.sqrt(dvn * dvn + dve * dve + dvu * dvu) <= self.cfg.own_echo_speed_mps

    # ---------------------------------------------------------------- predict
    def predict(self, now: float) -> TrackSet:
        """Drop tracks older than ``drop_after_s`` and dead-reckon the rest to ``now``."""
        n = self._n
        if n == 0:
            return TrackSet.empty(now)
        self._sync()
        age = now - self._f[:n, self._T]
        dead = np.flatnonzero(age > self.cfg.drop_after_s)
        if dead.size:
            # Highest rows first so that swap-removal never moves a row still to be removed.
            for row in dead[::-1]:
                self._remove_row(int(row))
            self.counters["dropped"] += int(dead.size)
            n = self._n
            if n == 0:
                return TrackSet.empty(now)
            self._sync()  # removal moved rows
            age = now - self._f[:n, self._T]
        age_c = np.maximum(age, 0.0)
        f = self._f[:n]
        vel = f[:, self._VEL].copy()
        pos = f[:, self._POS] + vel * age[:, None]
        sigma = f[:, self._SIG] + f[:, self._GROW] * age_c
        return TrackSet(
            t_s=now,
            ids=self._ids[:n].copy(),
            is_radar=self._radar[:n].copy(),
            pos_ned=pos,
            vel_ned=vel,
            sigma_m=sigma,
            stale=age > self.cfg.stale_after_s,
            stationary=self._stationary[:n].copy(),
            suspect=self._suspect[:n].copy(),
            age_s=age_c,
            emitter_type=self._emitter[:n].copy(),
            updates=self._i[:n, self._UPD].copy(),
            sigma_report_m=f[:, self._MEAS].copy(),
        )


def _adsb_measured_sigma(st: list[float], gain: float, prior_reports: float, sigma0_m: float, floor_m: float) -> float:
    """The 1-sigma uncertainty (m) of a filtered ADS-B position, from its filter state ``st``
    (:attr:`Tracker._adsb`, the latest report folded in) and ``gain``
    (``tracking.adsb_position_gain``), at least ``floor_m`` (``tracking.adsb_sigma_floor_m``: an
    error all the reports share, such as the intruder's own GNSS error, leaves no trace in the
    innovations).

    The filter's position error variance is ``rho`` report variances: ``rho <- (1 - g)^2 rho +
    g^2`` with ``g = max(gain, 1/k)`` at the k-th report, so ``1/k`` while the gain is ``1/k``
    (the mean of k reports) and then geometrically to ``rho_s = gain / (2 - gain)`` (0.11 at 0.2):
    a function of k alone, evaluated here in closed form. An innovation has variance
    ``sigma^2 (1 + rho)``; each is normalised by the steady ``1 + rho_s``, which counts the first
    few innovations (``rho`` larger) as a little noisier than they are: conservative, and it keeps
    the per-report work to three sums. The report noise, per horizontal axis and vertically, is
    the mean of those samples with ``sigma0_m`` (``tracking.position_sigma_m``) counted as
    ``prior_reports`` of them, the larger of the two. The filter leaves ``sqrt(rho)`` of it; a
    reported velocity that is biased leaves a lag of ``(1 - g)`` times the mean innovation, added
    in full (the mean's own noise with it: conservative). With reports as noisy as ``sigma0_m``
    this is about the filter's ``sqrt(rho) sigma0_m`` (0.33 ``sigma0_m`` steady at 0.2) plus the
    mean's noise; with exact reports it falls as the prior's weight does."""
    k = st[3]
    rho_s = gain / (2.0 - gain)
    if k <= 1.0:
        g, rho = 1.0, 1.0  # the first report, or a restart: the report as it stands
    else:
        g = max(gain, 1.0 / k)
        k_mean = math.floor(1.0 / gain + 1e-9)  # the last report of the expanding mean (5 at 0.2)
        if k <= k_mean:
            rho = 1.0 / k
        else:
            rho = rho_s + (1.0 / k_mean - rho_s) * (1.0 - gain) ** (2.0 * (k - k_mean))
    w = 1.0 / (1.0 + rho_s)
    n = st[6] + prior_reports
    prior = prior_reports * sigma0_m * sigma0_m
    var = max(0.5 * w * st[4] + prior, w * st[5] + prior) / n
    lag = (1.0 - g) * math.sqrt(st[0] * st[0] + st[1] * st[1] + st[2] * st[2])
    return max(floor_m, math.sqrt(var * rho) + lag)


def window_slope(
    window: Iterable[tuple[float, float, float, float]], sigma_cap_m: float
) -> tuple[tuple[float, float, float], float]:
    """Least-squares velocity over ``window``'s rows ``(t_s, north_m, east_m, down_m)`` (at least
    3, times distinct) and the chi-square (3 degrees of freedom) of that slope against its own
    noise: ``sum_a b_a^2 Sxx / s_a^2`` with ``Sxx = sum (t - mean t)^2`` and ``s_a`` axis ``a``'s
    residual scatter about the fitted line (``n - 2`` degrees of freedom), capped at
    ``sigma_cap_m``. Returns ``((v_north, v_east, v_down) m/s, chi2)``; ``chi2`` is ``inf`` for a
    slope with no scatter at all (a noiseless mover) and 0 for no slope and no scatter."""
    rows = list(window)
    n = len(rows)
    t_mean = sum(r[0] for r in rows) / n
    dts = [r[0] - t_mean for r in rows]
    sxx = sum(d * d for d in dts)
    cap2 = sigma_cap_m * sigma_cap_m
    v: list[float] = []
    chi2 = 0.0
    for a in (1, 2, 3):
        z_mean = sum(r[a] for r in rows) / n
        dz = [r[a] - z_mean for r in rows]
        sxz = sum(d * e for d, e in zip(dts, dz))
        b = sxz / sxx
        s2 = min(max(sum(e * e for e in dz) - b * sxz, 0.0) / (n - 2), cap2)
        v.append(b)
        if b != 0.0:
            chi2 += b * b * sxx / s2 if s2 > 0.0 else math.inf
    return (v[0], v[1], v[2]), chi2


__all__ = [
    "COUNTER_NAMES",
    "FUTURE_TOLERANCE_S",
    "JUMP_REINIT_COUNT",
    "MATURE_UPDATES",
    "NO_EMITTER_TYPE",
    "STATIONARY_WINDOW_MIN",
    "STATIONARY_WINDOW_SAMPLES",
    "SUSPECT_REASONS",
    "TWIN_BIT",
    "SuspectEvent",
    "TrackSet",
    "Tracker",
    "base_track_id",
    "is_shadow_id",
    "window_slope",
]
