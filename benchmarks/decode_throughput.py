"""Decode throughput of a raw 1000-frame bag: frames/s and peak memory of reading it back.

Converts ../shared/data/7scenes-redkitchen into a raw ROS1 and a raw ROS2 bag in a temporary
folder (not timed), then times a full pass of the bag source (stamp scan + decoding, every
frame as RGBDFrame) `--repeats` times and reports the median.

    python benchmarks/decode_throughput.py [--repeats 3] [--formats ros1 ros2] [--keep DIR]
"""

from __future__ import annotations

import argparse
import resource
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared" / "data" / "7scenes-redkitchen"


def peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--formats", nargs="+", default=["ros1", "ros2"])
    ap.add_argument("--keep", type=Path, default=None, help="write the bags here and keep them")
    args = ap.parse_args()
    if not SHARED.exists():
        print(f"skipped: {SHARED} is absent", file=sys.stderr)
        return 0
    from slam.config import load_config
    from slam.sources import open_source
    from slam.sources.bag_writer import write_bag

    cfg = load_config()
    tmp_ctx = tempfile.TemporaryDirectory(prefix="slam-bench-") if args.keep is None else None
    work = Path(tmp_ctx.name) if tmp_ctx else args.keep
    work.mkdir(parents=True, exist_ok=True)
    print(f"| bag | frames | size MB | decode frames/s (median of {args.repeats}) | peak RSS MB |")
    print("|---|---|---|---|---|")
    for fmt in args.formats:
        bag = work / ("redkitchen.bag" if fmt == "ros1" else "redkitchen-ros2")
        if not bag.exists():
            write_bag(open_source(SHARED, cfg), bag, format=fmt)
        size_mb = sum(p.stat().st_size for p in ([bag] if bag.is_file() else bag.iterdir())) / 2**20
        rates = []
        n = 0
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            src = open_source(bag, cfg)
            n = 0
            for frame in src:
                n += 1
            rates.append(n / (time.perf_counter() - t0))
        print(f"| {fmt} raw | {n} | {size_mb:.0f} | {statistics.median(rates):.0f} | {peak_rss_mb():.0f} |")
    if tmp_ctx:
        tmp_ctx.cleanup()
    return 0


if __name__ == "__main__":
    sys.exit(main())
