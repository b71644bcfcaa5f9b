"""Measure the camera side-car against a real PX4 SITL SIH: start PX4 (``PX4_SITL_BUILD``, a free instance),
hover over a pad with MAVSDK, and print the frame rate, stamp steps, stamp-to-arrival latency, HIL_STATE_QUATERNION
rate, the side-car's clock offset, the marker's pixel against PX4's reported position, and the landing result.

    PX4_SITL_BUILD=/work/px4/src/build/px4_sitl_nolockstep python tools/px4_sidecar_check.py [--hover-s 10] [--json OUT]

PX4's boot clock is the host's monotonic clock in the nolockstep build, so latency = arrival − stamp there.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import asyncio
import json
import platform
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tests.px4 import sitl
from tests.px4.sidecar_flight import hover_over_pad, summary


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--hover-s", type=float, default=10.0)
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()
    build, why = sitl.find_build()
    if build is None:
        print(why, file=sys.stderr)
        return 2
    with tempfile.TemporaryDirectory() as tmp, sitl.claim_instance() as n:
        px4 = sitl.start(build, Path(tmp) / "px4", n)
        try:
            numbers = hover_over_pad(px4, args.hover_s)
            out = summary(asyncio.run(numbers))
        finally:
            sitl.stop(px4)
    out["px4_ready_s"] = px4.ready_s
    out["instance"] = n
    out["machine"] = f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, load {os.getloadavg()}"
    text = json.dumps(out, indent=2)
    print(text)
    if args.json:
        args.json.write_text(text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
