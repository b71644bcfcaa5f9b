"""Print the differential table, mock vs real PX4 SITL SIH (tests/px4/differential.py's scripted flight).

    PX4_SITL_BUILD=/work/px4/src/build/px4_sitl_nolockstep python tools/px4_differential.py [--seed N]
        [--only px4|mock]

Starts one PX4 instance (tests/px4/sitl.py: a free instance N, a fresh working directory, MIS_TAKEOFF_ALT 5,
COM_OBL_RC_ACT 4), flies the script against it, stops it, then flies the same script against the in-process
mock (1×, fidelity px4) and prints the side-by-side table (Markdown). Exit status 1 if a judged row differs,
2 without a PX4 build.
"""

from __future__ import annotations

import argparse
import pickle
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tests.px4 import differential as diff
from tests.px4 import sitl


def fly_px4() -> diff.Trace:
    build, why = sitl.find_build()
    if build is None:
        print(why, file=sys.stderr)
        raise SystemExit(2)
    with tempfile.TemporaryDirectory(prefix="px4-diff-") as tmp, sitl.claim_instance() as n:
        px4 = sitl.start(build, Path(tmp) / "px4", n, dict(diff.PARAMS))
        try:
            print(f"PX4 instance {n} ready in {px4.ready_s:.1f} s", file=sys.stderr)
            return diff.fly(diff.Endpoint.px4(n), "px4")
        finally:
            sitl.stop(px4)


def fly_mock(seed: int) -> diff.Trace:
    with diff.run_mock(seed) as port:
        return diff.fly(diff.Endpoint.mock(port), "mock")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seed", type=int, default=1, help="the mock's noise seed")
    ap.add_argument("--save", type=Path, help="pickle the traces (px4, mock) here for a closer look")
    ap.add_argument("--only", choices=("px4", "mock"), help="fly one side and print its figures")
    args = ap.parse_args(argv)
    if args.only is not None:
        trace = fly_px4() if args.only == "px4" else fly_mock(args.seed)
        for k, v in diff.figures(trace).items():
            print(f"{k}: {v}")
        for k, v in sorted(diff.rates(trace).items()):
            print(f"rate {k}: {v:.2f}")
        print("texts:", [t for _, t in trace.texts])
        return 0
    px4 = fly_px4()
    mock = fly_mock(args.seed)
    if args.save is not None:
        args.save.write_bytes(pickle.dumps((px4, mock)))
    rows = diff.compare(px4, mock)
    print(diff.table(rows))
    bad = [r.name for r in rows if not r.ok]
    print(f"\n{len(bad)} judged row(s) differ: {bad}" if bad else "\nall judged rows agree")
    return 1 if bad else 0


if __name__ == "__main__":
    raise SystemExit(main())
