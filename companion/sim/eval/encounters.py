"""Seeded pairwise encounters, sampled at the closest point of approach and back-projected.

Ownship (the arena's airframe: fixed wing, 20 m/s cruise) starts at the origin at
``OWN_ALT_M``, heading north, and flies one straight leg north of length
``2 * t_cpa_s * cruise`` (so the encounter happens half-way and there is as much time after the
CPA as before it, to see the mission restored). ``duration_s`` is twice the nominal flight time:
an avoidance that does not bring the vehicle to the last waypoint within 2x the nominal time
counts as not completed.

Distributions (all independent; ``U`` uniform), for the ``straight`` variant:

============================  ===============================================================
time to CPA ``t_cpa_s``        U[40, 70] s (the look-ahead and advisory time are 60 s)
horizontal miss ``hmd_m``      U[0, 600] m (0 to 4 RS), on a random side (±1, p = 1/2)
vertical miss ``vmd_m``        U[-90, 90] m (intruder above is positive; 3x the NMAC 30.5 m)
approach angle                 U[0, 360) deg: intruder course minus ownship course
                               (180 = head-on, 0 = same direction)
intruder speed                 U[15, 40] m/s horizontal
intruder vertical rate         0 with p = 1/2, else U[-3, 3] m/s
============================  ===============================================================

The intruder's position at the CPA is ownship's there plus the miss vector: horizontally
``hmd`` perpendicular to the relative velocity (which makes it the horizontal CPA of straight
flight), vertically ``vmd``; its start is that point minus ``t_cpa`` times its velocity.
Rejected and redrawn (from the same index's generator, so still a function of the index):
geometries whose horizontal relative speed is under 15 m/s (an intruder that barely closes, whose
"CPA" is a long formation flight) or that start within 4 RS (600 m) of ownship.

Variants:

- ``manoeuvring``: as ``straight``, plus 1 or 2 intruder manoeuvres (non-overlapping), each
  starting at U[0, t_cpa + 10] s and lasting U[5, 20] s: with p = 0.6 a turn at U[1.5, 4] deg/s
  to a random side, else a climb or descent at U[1, 3] m/s. The sampled CPA is then the CPA the
  intruder would have had without manoeuvring; the paired unequipped run is the reference.
- ``degraded``: straight intruders, surveillance with 15 m (1-sigma, per horizontal axis)
  position noise, 7.5 m altitude noise, a report latency of U[1, 2] s (stale positions stamped
  on arrival, see ``sim_vehicle.traffic``) and 20 % dropouts.
- ``well_clear``: as ``straight``, sampled around the crewed well-clear volume
  (``safety.crewed_volume``, 609.6 m x 76.2 m) instead of the 150 m one: time to CPA U[60, 100] s,
  horizontal miss U[0, 2438.4] m (0 to 4 radii), vertical miss U[-228.6, 228.6] m (3 half-heights),
  starts at least 2438.4 m away (the rejection of nearer starts favours the larger misses: mean
  |miss| about 1,320 m rather than 1,219 m). The set that judges the crewed volume (fly it with
  the volume on); the light aircraft intruder is crewed.

Every draw comes from ``numpy.random.default_rng([seed, variant code, index])``: encounter
``index`` is the same whatever process or worker flies it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from sim_vehicle.scenario import Scenario, scenario_from_dict

Variant = Literal["straight", "manoeuvring", "degraded", "well_clear"]
VARIANTS: tuple[str, ...] = ("straight", "manoeuvring", "degraded", "well_clear")
#: The sets the evaluation reports by default (``well_clear`` is for the crewed volume).
STANDARD_VARIANTS: tuple[str, ...] = ("straight", "manoeuvring", "degraded")
_VARIANT_CODE = {"straight": 0, "manoeuvring": 1, "degraded": 2, "well_clear": 3}


ORIGIN = {"lat_deg": 47.397742, "lon_deg": 8.545594, "alt_amsl_m": 488.0}
OWN_ALT_M = 150.0
OWN_SPEED_MPS = 20.0
INTRUDER_ID = 0xA0E001
MIN_REL_SPEED_MPS = 15.0
MIN_START_RANGE_M = 600.0
OWN_VEHICLE: dict[str, Any] = {
    "type": "fixed_wing", "cruise_speed_mps": OWN_SPEED_MPS, "min_speed_mps": 14.0, "max_speed_mps": 30.0,
    "max_bank_deg": 35.0, "max_climb_mps": 5.0, "max_descent_mps": 4.0,
}


@dataclass(frozen=True, kw_only=True)
class _Geometry:
    """The CPA distributions of a set (see the module doc): ``t_cpa_s`` and the largest
    horizontal and vertical misses (uniform), and the smallest start range (metres)."""

    t_cpa_s: tuple[float, float]
    hmd_max_m: float
    vmd_max_m: float
    min_start_m: float


_GEOMETRY = _Geometry(t_cpa_s=(40.0, 70.0), hmd_max_m=600.0, vmd_max_m=90.0, min_start_m=MIN_START_RANGE_M)
_WELL_CLEAR_GEOMETRY = _Geometry(t_cpa_s=(60.0, 100.0), hmd_max_m=4 * 609.6, vmd_max_m=3 * 76.2, min_start_m=4 * 609.6)


@dataclass(frozen=True, kw_only=True)
class IntruderManoeuvre:
    """An intruder manoeuvre (sim-time start and duration; turn rate deg/s clockwise, or climb m/s)."""

    t_s: float
    duration_s: float
    turn_rate_dps: float = 0.0
    climb_mps: float | None = None


@dataclass(frozen=True, kw_only=True)
class Encounter:
    """One sampled encounter: the geometry at the CPA and everything needed to fly it."""

    index: int
    seed: int
    variant: str
    t_cpa_s: float
    hmd_m: float  # signed: positive = intruder to the right of the relative-velocity line
    vmd_m: float  # intruder above ownship at the CPA (positive)
    approach_deg: float
    intruder_speed_mps: float
    intruder_vz_mps: float
    start_ned: tuple[float, float, float]
    velocity_ned: tuple[float, float, float]
    manoeuvres: tuple[IntruderManoeuvre, ...] = ()
    position_noise_m: float = 0.0
    altitude_noise_m: float = 0.0
    latency_s: float = 0.0
    dropout_prob: float = 0.0
    leg_m: float = field(default=0.0)

    def as_dict(self) -> dict[str, Any]:
        return {
            "index": self.index, "variant": self.variant, "t_cpa_s": round(self.t_cpa_s, 3),
            "hmd_m": round(self.hmd_m, 2), "vmd_m": round(self.vmd_m, 2), "approach_deg": round(self.approach_deg, 2),
            "intruder_speed_mps": round(self.intruder_speed_mps, 2), "intruder_vz_mps": round(self.intruder_vz_mps, 2),
            "manoeuvres": len(self.manoeuvres), "latency_s": round(self.latency_s, 3),
        }


def sample_encounter(index: int, seed: int = 1, variant: str = "straight") -> Encounter:
    """Encounter ``index`` of the set ``(seed, variant)`` (see the module doc)."""
    if variant not in _VARIANT_CODE:
        raise ValueError(f"unknown encounter variant {variant!r} (expected one of {', '.join(VARIANTS)})")
    if index < 0:
        raise ValueError(f"encounter index must be >= 0, got {index}")
    rng = np.random.default_rng([int(seed), _VARIANT_CODE[variant], int(index)])
    geo = _WELL_CLEAR_GEOMETRY if variant == "well_clear" else _GEOMETRY
    for _ in range(1000):
        t_cpa = rng.uniform(*geo.t_cpa_s)
        hmd = rng.uniform(0.0, geo.hmd_max_m) * (1.0 if rng.random() < 0.5 else -1.0)
        vmd = rng.uniform(-geo.vmd_max_m, geo.vmd_max_m)
        approach = rng.uniform(0.0, 360.0)
        speed = rng.uniform(15.0, 40.0)
        vz = 0.0 if rng.random() < 0.5 else rng.uniform(-3.0, 3.0)
        course = math.radians(approach)
        vi = np.array([speed * math.cos(course), speed * math.sin(course)])
        vr = vi - np.array([OWN_SPEED_MPS, 0.0])
        rel_speed = float(np.hypot(*vr))
        if rel_speed < MIN_REL_SPEED_MPS:
            continue
        perp = np.array([-vr[1], vr[0]]) / rel_speed  # right of the relative velocity
        own_cpa = np.array([OWN_SPEED_MPS * t_cpa, 0.0])
        intr_cpa = own_cpa + hmd * perp
        start_h = intr_cpa - vi * t_cpa
        start_alt = OWN_ALT_M + vmd - vz * t_cpa
        if math.hypot(float(start_h[0]), float(start_h[1]), start_alt - OWN_ALT_M) < geo.min_start_m:
            continue
        break
    else:  # pragma: no cover - the acceptance probability is far above 1e-300
        raise RuntimeError(f"no acceptable geometry for encounter {index}")
    manoeuvres: tuple[IntruderManoeuvre, ...] = ()
    noise = alt_noise = latency = dropout = 0.0
    if variant == "manoeuvring":
        count = 1 if rng.random() < 0.5 else 2
        starts = sorted(rng.uniform(0.0, t_cpa + 10.0, count))
        out = []
        t_free = 0.0
        for t0 in starts:
            dur = rng.uniform(5.0, 20.0)
            t0 = max(float(t0), t_free)
            sign = 1.0 if rng.random() < 0.5 else -1.0
            if rng.random() < 0.6:
                out.append(IntruderManoeuvre(t_s=t0, duration_s=dur, turn_rate_dps=sign * rng.uniform(1.5, 4.0)))
            else:
                out.append(IntruderManoeuvre(t_s=t0, duration_s=dur, climb_mps=sign * rng.uniform(1.0, 3.0)))
            t_free = t0 + dur
        manoeuvres = tuple(out)
    elif variant == "degraded":
        noise, alt_noise, dropout = 15.0, 7.5, 0.2
        latency = rng.uniform(1.0, 2.0)
    return Encounter(
        index=int(index), seed=int(seed), variant=variant, t_cpa_s=float(t_cpa), hmd_m=float(hmd), vmd_m=float(vmd),
        approach_deg=float(approach), intruder_speed_mps=float(speed), intruder_vz_mps=float(vz),
        start_ned=(float(start_h[0]), float(start_h[1]), -float(start_alt)),
        velocity_ned=(float(vi[0]), float(vi[1]), -float(vz)), manoeuvres=manoeuvres,
        position_noise_m=noise, altitude_noise_m=alt_noise, latency_s=float(latency), dropout_prob=dropout,
        leg_m=2.0 * float(t_cpa) * OWN_SPEED_MPS,
    )


def encounter_scenario(enc: Encounter) -> Scenario:
    """The scenario that flies ``enc`` (validated like a scenario file)."""
    nominal_s = enc.leg_m / OWN_SPEED_MPS
    traffic: dict[str, Any] = {
        "id": INTRUDER_ID, "sensor": "adsb", "callsign": "ENC",
        "position": {"north_m": enc.start_ned[0], "east_m": enc.start_ned[1], "alt_m": -enc.start_ned[2]},
        "velocity": {"north_mps": enc.velocity_ned[0], "east_mps": enc.velocity_ned[1], "up_mps": -enc.velocity_ned[2]},
    }
    if enc.manoeuvres:
        traffic["manoeuvres"] = [
            {"t_s": m.t_s, "duration_s": m.duration_s, "turn_rate_dps": m.turn_rate_dps, "climb_mps": m.climb_mps}
            for m in enc.manoeuvres
        ]
    data = {
        "name": f"enc_{enc.variant}_{enc.seed}_{enc.index}",
        "origin": ORIGIN,
        "duration_s": 2.0 * nominal_s,
        "vehicle": {**OWN_VEHICLE, "start": {"north_m": 0.0, "east_m": 0.0, "alt_m": OWN_ALT_M, "heading_deg": 0.0}},
        "mission": [{"north_m": 0.0, "east_m": 0.0, "alt_m": OWN_ALT_M}, {"north_m": enc.leg_m, "east_m": 0.0, "alt_m": OWN_ALT_M}],
        "traffic": [traffic],
        "surveillance": {
            "adsb_rate_hz": 1.0, "position_noise_m": enc.position_noise_m, "altitude_noise_m": enc.altitude_noise_m,
            "dropout_prob": enc.dropout_prob, "latency_s": enc.latency_s,
            "seed": (int(enc.seed) * 1_000_003 + int(enc.index)) % (2**31),
        },
    }
    return scenario_from_dict(data, source=data["name"])


__all__ = ["Encounter", "IntruderManoeuvre", "STANDARD_VARIANTS", "VARIANTS", "encounter_scenario", "sample_encounter"]
