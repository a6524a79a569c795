"""Markdown results table from the lane's results file (one JSON object per flight):

    python -m tests.autopilot.report autopilot-results.jsonl

The file is written by the lane to its pytest temporary directory, and also to
``$AUTOPILOT_RESULTS`` when that is set."""

from __future__ import annotations

import json
import sys

ORDER = ("arducopter", "arduplane", "px4quad", "px4plane")


def table(rows: list[dict]) -> str:
    rows = sorted(rows, key=lambda r: (ORDER.index(r["vehicle"]) if r["vehicle"] in ORDER else 9, not r["companion"],
                                       r["geometry"]))
    out = ["| vehicle | geometry | companion | min horizontal sep. (m) | min 3-D sep. (m) | inside RS | uploads ok / failed | restores | first ADS-B -> avoidance accepted (s) | mission restored | completed | wall (s) |",
           "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        t = r.get("report_to_accept_s")
        note = f" (companion exited {r['companion_exit']})" if r.get("companion_exit") is not None else ""
        out.append(
            f"| {r['vehicle']} | {r['geometry']} | {'yes' if r['companion'] else 'no'}{note} | "
            f"{' / '.join(f'{x:.1f}' for x in r['min_horizontal_m'])} | {' / '.join(f'{x:.1f}' for x in r['min_3d_m'])} | "
            f"{'YES' if any(r['lost']) else 'no'} | "
            + (f"{r['uploads_ok']} / {r['uploads_failed']} | {r['restores']} | {'-' if t is None else f'{t:.1f}'} | "
               f"{'yes' if r['restored'] else 'NO'} | " if r["companion"] else "- | - | - | - | ")
            + f"{'yes' if r['completed'] else 'NO'} | {r['wall_s']:.0f} |")
    return "\n".join(out)


def main(argv: list[str]) -> int:
    rows: list[dict] = []
    for path in argv:
        with open(path) as f:
            rows += [json.loads(line) for line in f if line.strip()]
    # A flight flown twice (two runs appended to one file): the last one counts.
    last = {(r["vehicle"], r["geometry"], r["companion"]): r for r in rows}
    print(table(list(last.values())))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
