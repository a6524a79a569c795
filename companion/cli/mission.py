"""``companion mission download|upload|clear``: mission tools over any supported link URL.

Exit status 0 on success, 1 on any failure with one line on stderr naming the cause (no
heartbeat within the timeout, the vehicle's rejection reason, a malformed file with its line).
Uploads are verified by downloading the mission back (compared by meaning: ArduPilot reports
frame 6 as 3, PX4 NaN params, ...) before ``--current`` is applied; on failure the previous
mission is put back. On ArduPilot the upload writes only the items that changed, in place
(MISSION_WRITE_PARTIAL_LIST), so a vehicle flying the mission never sees it truncated (see
:class:`companion.mavlink.mission_protocol.UploadAndVerify`). On ArduPilot, item 0 (home) is
kept as the vehicle reports it: the file's item 0 is replaced by the vehicle's home before
uploading.
"""

from __future__ import annotations

import argparse
import asyncio
import sys
from dataclasses import replace
from typing import Any

from companion.config import CompanionConfig, ConfigError, load_config
from companion.mavlink.messages import MissionCurrent
from companion.runtime.link import LinkError
from companion.mavlink.mission_file import MissionFileError, read_mission_file, write_mission_file
from companion.mavlink.mission_protocol import (
    ClearTransfer,
    DownloadTransfer,
    Flavour,
    MissionError,
    UploadAndVerify,
    UploadTransfer,
)
from companion.runtime.vehicle_link import VehicleLink, run_transfer, timing_from_config


def configure(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="mission_command", metavar="ACTION", required=True)

    def common(p: argparse.ArgumentParser) -> None:
        p.add_argument("--connect", metavar="URL", default=argparse.SUPPRESS,
                       help="udpin:HOST:PORT | udpout:HOST:PORT | tcp:HOST:PORT | /dev/ttyX[,BAUD] "
                       "(default: mavlink.connect from the config)")
        p.add_argument("--wait-s", type=float, default=10.0, metavar="S",
                       help="how long to wait for the autopilot's heartbeat (default 10)")

    p = sub.add_parser("download", help="save the vehicle's mission to a QGC WPL 110 file")
    common(p)
    p.add_argument("--out", required=True, metavar="FILE", help="file to write (QGC WPL 110)")
    p = sub.add_parser("upload", help="upload a QGC WPL 110 mission file, verify it, restore on failure")
    common(p)
    p.add_argument("file", metavar="FILE", help="QGC WPL 110 mission file (e.g. from MAVProxy 'wp save')")
    p.add_argument("--current", type=int, metavar="SEQ", default=None,
                   help="make item SEQ the active one after the upload")
    p.add_argument("--no-verify", action="store_true", help="skip the download-back verification (not advised)")
    p = sub.add_parser("clear", help="clear the vehicle's mission")
    common(p)


def _fail(message: str) -> int:
    print(f"companion mission: error: {message}", file=sys.stderr)
    return 1


def run(args: argparse.Namespace) -> int:
    try:
        cfg = load_config(getattr(args, "config", None))
        items = read_mission_file(args.file) if args.mission_command == "upload" else None
    except (ConfigError, MissionFileError) as exc:
        return _fail(str(exc))
    url = getattr(args, "connect", None) or cfg.mavlink.connect
    try:
        return asyncio.run(_main(args, cfg, url, items))
    except (LinkError, MissionError, MissionFileError) as exc:
        return _fail(str(exc))


async def _main(args: argparse.Namespace, cfg: CompanionConfig, url: str, items: Any) -> int:
    timing = timing_from_config(cfg.mission)
    async with VehicleLink(cfg.mavlink, url=url) as link:
        vehicle = await link.wait_for_vehicle(args.wait_s)
        peer = link.peer()
        print(f"vehicle: system {vehicle.system_id}, {vehicle.flavour.value} on {link.conn.local_url()}")
        cmd = args.mission_command
        if cmd == "download":
            res = await run_transfer(link, DownloadTransfer(peer, timing))
            write_mission_file(args.out, res.items)
            print(f"downloaded {len(res.items)} items to {args.out}")
            return 0
        if cmd == "clear":
            await run_transfer(link, ClearTransfer(peer, timing))
            print("mission cleared")
            return 0
        # upload
        previous = (await run_transfer(link, DownloadTransfer(peer, timing))).items
        if peer.flavour is Flavour.ARDUPILOT and items and previous:
            items = [replace(previous[0], seq=0, current=items[0].current)] + list(items[1:])
        if args.no_verify or not cfg.mission.verify_uploads:
            res = await run_transfer(link, UploadTransfer(items, peer, timing))
            print(f"uploaded {res.count} items (not verified)")
            return 0
        # The item the vehicle flies now (MISSION_CURRENT is streamed by default by ArduPilot and
        # PX4): the write plan leaves it for last, and keeps it inside the mission when shortening.
        latest = link.bus.latest(MissionCurrent)
        flying = latest.seq if latest is not None and latest.src_system == vehicle.system_id else None
        t = UploadAndVerify(items, peer, timing, current_seq=args.current, last_known_good=previous,
                            vehicle_current_seq=flying)
        await run_transfer(link, t)
        cur = f", item {args.current} current" if args.current is not None else ""
        print(f"uploaded and verified {len(items)} items{cur}")
        return 0
