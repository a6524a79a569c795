"""Codec throughput: encode + decode of a realistic telemetry mix, in messages per second; and
decode of an ADS-B flood by the traffic fast path, the general path and raw pymavlink.

Run: ``.venv/bin/python -m bench.codec`` (prints figures; not a test).
"""

from __future__ import annotations

import time

from companion.mavlink import codec
from companion.mavlink.codec import AdsbVehicle, GlobalPositionInt, Heartbeat, MissionItemInt, Parser, Sender
from companion.core.model import MissionItem

MIX = [
    GlobalPositionInt(time_boot_ms=1, lat_deg=47.3977421, lon_deg=8.5455941, alt_amsl_m=588.1, relative_alt_m=100.0,
                      vn_mps=20.0, ve_mps=0.5, vd_mps=0.0, heading_deg=1.5),
    AdsbVehicle(icao_address=0xA1B2C3, lat_deg=47.4, lon_deg=8.5, alt_m=600.0, heading_deg=180.0,
                hor_velocity_mps=40.0, callsign="INTR1", flags=0x1F),
    Heartbeat(type=1, autopilot=3),
    MissionItemInt(target_system=1, target_component=1, item=MissionItem(seq=3, lat_deg=47.4, lon_deg=8.5, alt_m=100)),
]


def run(n: int = 100_000) -> dict[str, float]:
    s = Sender(system_id=1, component_id=1)
    msgs = [MIX[i % len(MIX)] for i in range(n)]
    t0 = time.perf_counter()
    frames = [s.encode(m) for m in msgs]
    t1 = time.perf_counter()
    p = Parser()
    blob = b"".join(frames)
    out = []
    for i in range(0, len(blob), 1400):  # UDP-sized chunks
        out += p.feed(blob[i : i + 1400])
    t2 = time.perf_counter()
    assert len(out) == n, (len(out), p.stats)
    enc, dec = n / (t1 - t0), n / (t2 - t1)
    return {"encode_msgs_per_s": enc, "decode_msgs_per_s": dec, "encode_plus_decode_msgs_per_s": n / (t2 - t0)}


def traffic(n: int = 50_000) -> dict[str, float]:
    """ADSB_VEHICLE frames in 1400-byte datagrams: ``Parser()`` (fast path), ``Parser(fast_traffic=
    False)`` (pymavlink decode + conversion) and pymavlink's own ``parse_buffer``, msg/s."""
    from pymavlink.dialects.v20 import ardupilotmega as apm

    s = Sender(system_id=1, component_id=1)
    frames = [s.encode(AdsbVehicle(icao_address=0x100000 + i % 200, lat_deg=47.4 + 1e-5 * i, lon_deg=8.5,
                                   alt_m=600.0, heading_deg=90.0, hor_velocity_mps=30.0, callsign=f"T{i % 200:04d}",
                                   flags=0x1F)) for i in range(n)]
    grams: list[bytes] = []
    cur = b""
    for f in frames:
        if len(cur) + len(f) > 1400:
            grams.append(cur)
            cur = b""
        cur += f
    grams.append(cur)
    out: dict[str, float] = {}
    for name, p in (("fast_path", Parser()), ("general_path", Parser(fast_traffic=False))):
        t0 = time.perf_counter()
        got = sum(len(p.feed(g, end_of_datagram=True)) for g in grams)
        out[f"{name}_msgs_per_s"] = got / (time.perf_counter() - t0)
        assert got == n, (name, got, p.stats)
    mav = apm.MAVLink(None)
    mav.robust_parsing = True
    t0 = time.perf_counter()
    got = sum(len(mav.parse_buffer(g) or ()) for g in grams)
    out["pymavlink_parse_buffer_msgs_per_s"] = got / (time.perf_counter() - t0)
    return out


def main() -> None:
    print(f"crc implementation: {codec.crc_implementation()}")
    res = run()
    for k, v in res.items():
        print(f"{k}: {v:,.0f}")
    for k, v in traffic().items():
        print(f"adsb {k}: {v:,.0f}")


if __name__ == "__main__":
    main()
