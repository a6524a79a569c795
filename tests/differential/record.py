"""Re-record the real autopilots' answers to the differential script (run by hand when the
script changes): ``python -m tests.differential.record [ardupilot] [px4]``."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from tests.differential import targets
from tests.differential.wire_script import Ctx, run_script

HERE = Path(__file__).resolve().parent


def main(argv: list[str]) -> int:
    for flavour in argv or ["ardupilot", "px4"]:
        if flavour == "ardupilot":
            d, why = targets.ardupilot_dir()
            ctx, out = (targets.ardupilot_target(d) if d else None), HERE / "recorded_ardupilot_copter.json"
        else:
            d, why = targets.px4_dir()
            ctx, out = (targets.px4_target(d) if d else None), HERE / "recorded_px4_sih_quad.json"
        if ctx is None:
            print(f"{flavour}: skipped: {why}", file=sys.stderr)
            continue
        with ctx as (a, b):
            rec = run_script(Ctx(flavour=flavour, a=a, b=b))
        out.write_text(json.dumps(rec, indent=1) + "\n")
        print(f"{flavour}: wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
