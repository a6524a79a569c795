"""Seeded generator of hostile MAVLink datagrams (no hypothesis: 100,000 cases must be cheap).

Every case starts from real packets of the ardupilotmega dialect (MAVLink 2 plain and signed,
MAVLink 1) and applies one mutation: random bytes, truncation, a flipped bit (bad CRC), a
changed length byte, an unknown message id, bad incompatibility flags, bytes inserted or
deleted, a start marker followed by noise, two frames glued with garbage between, or an
oversized blob. ``MUTATIONS`` names them; ``Fuzzer.counts`` says how many of each were made.
"""

from __future__ import annotations

import random

from companion.mavlink.codec import (
    AdsbVehicle,
    CommandLong,
    GlobalPositionInt,
    Heartbeat,
    MissionCount,
    MissionItemInt,
    ObstacleDistance3d,
    Sender,
    Statustext,
)
from companion.core.model import MissionItem

MUTATIONS = ("random", "truncate", "bitflip", "length", "unknown_id", "incompat", "insert", "delete",
             "stx_noise", "glued", "oversize", "v1_bitflip", "signed_bitflip")

UNKNOWN_IDS = (3, 9, 10, 13, 14, 15, 16, 17, 25, 200, 255, 9000, 60000, 0xFFFFFF)


def sample_messages() -> list:
    item = MissionItem(seq=3, lat_deg=47.4, lon_deg=8.54, alt_m=120.0)
    return [
        Heartbeat(type=1, autopilot=3, base_mode=217, custom_mode=10, system_status=4),
        GlobalPositionInt(time_boot_ms=123456, lat_deg=47.39, lon_deg=8.54, alt_amsl_m=590.0, relative_alt_m=100.0,
                          vn_mps=20.0, ve_mps=0.5, vd_mps=-0.2, heading_deg=3.0),
        AdsbVehicle(icao_address=0xA1B2C3, lat_deg=47.41, lon_deg=8.55, altitude_type=1, alt_m=600.0,
                    heading_deg=180.0, hor_velocity_mps=40.0, ver_velocity_mps=0.0, callsign="SPOOF1",
                    emitter_type=1, tslc_s=1, flags=0x0F),
        ObstacleDistance3d(time_boot_ms=5, frame=1, obstacle_id=7, x_m=100.0, y_m=20.0, z_m=-100.0),
        MissionItemInt(target_system=1, target_component=196, item=item),
        MissionCount(target_system=1, target_component=196, count=5),
        Statustext(severity=4, text="fuzz"),
        CommandLong(target_system=1, target_component=1, command=511, param1=33.0, param2=1e5),
    ]


class Fuzzer:
    def __init__(self, seed: int, *, signing_key: bytes = bytes(range(32)), system_id: int = 1) -> None:
        self.rng = random.Random(seed)
        self.counts = {m: 0 for m in MUTATIONS}
        msgs = sample_messages()
        v2 = Sender(system_id=system_id, component_id=1)
        v1 = Sender(system_id=system_id, component_id=1, mavlink1=True)
        signed = Sender(system_id=system_id, component_id=1, signing_key=signing_key)
        signed.set_signing_time(1.7e9)
        self.v2 = [v2.encode(m) for m in msgs]
        self.v1 = [v1.encode(m) for m in msgs if m.MSG_ID < 256]
        self.signed = [signed.encode(m) for m in msgs]

    def _frame(self) -> bytearray:
        r = self.rng.random()
        pool = self.v2 if r < 0.6 else self.v1 if r < 0.8 else self.signed
        return bytearray(self.rng.choice(pool))

    def _flip(self, f: bytearray, lo: int = 1) -> bytearray:
        i = self.rng.randrange(lo, len(f))
        f[i] ^= 1 << self.rng.randrange(8)
        return f

    def datagram(self) -> bytes:
        rng = self.rng
        kind = rng.choice(MUTATIONS)
        self.counts[kind] += 1
        f = self._frame()
        if kind == "random":
            return rng.randbytes(rng.randint(1, 300))
        if kind == "truncate":
            return bytes(f[: rng.randint(1, len(f) - 1)])
        if kind == "bitflip":
            return bytes(self._flip(bytearray(rng.choice(self.v2))))
        if kind == "v1_bitflip":
            return bytes(self._flip(bytearray(rng.choice(self.v1))))
        if kind == "signed_bitflip":
            return bytes(self._flip(bytearray(rng.choice(self.signed))))
        if kind == "length":
            f[1] = rng.randrange(256)
            return bytes(f)
        if kind == "unknown_id":
            f = bytearray(rng.choice(self.v2))
            mid = rng.choice(UNKNOWN_IDS)
            f[7:10] = bytes((mid & 0xFF, (mid >> 8) & 0xFF, (mid >> 16) & 0xFF))
            return bytes(f)
        if kind == "incompat":
            f = bytearray(rng.choice(self.v2))
            f[2] = rng.choice((0x02, 0x04, 0x80, 0xFE, 0xFF))
            return bytes(f)
        if kind == "insert":
            i = rng.randrange(len(f))
            return bytes(f[:i] + rng.randbytes(rng.randint(1, 8)) + f[i:])
        if kind == "delete":
            i = rng.randrange(1, len(f))
            return bytes(f[:i] + f[i + rng.randint(1, 4):])
        if kind == "stx_noise":
            return bytes([rng.choice((0xFD, 0xFE))]) + rng.randbytes(rng.randint(1, 40))
        if kind == "glued":
            g = self._frame()
            return bytes(self._flip(f) + rng.randbytes(rng.randint(0, 20)) + g[: rng.randint(1, len(g))])
        # oversize: a blob far larger than any frame, full of start markers
        blob = bytearray(rng.randbytes(rng.randint(600, 2000)))
        for _ in range(20):
            blob[rng.randrange(len(blob))] = rng.choice((0xFD, 0xFE))
        return bytes(blob)
