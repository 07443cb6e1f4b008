"""Command line: `ticeboom demo`, `ticeboom bench`."""
import argparse
import json
import sys
from pathlib import Path

from .errors import TiceboomError


def _demo(args) -> int:
    from . import init
    from .demo import run_demo
    init(args.arch, threads=args.threads)
    summary = run_demo(Path(args.out), floes=args.floes, seconds=args.seconds, seed=args.seed,
                       progress=not args.quiet)
    print(json.dumps(summary, indent=1))
    return 0


def _bench(args) -> int:
    from .bench import main as bench_main
    return bench_main(args)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="ticeboom", description="3-D DEM of river ice booms (Hopkins & Tuthill 2002)")
    sub = p.add_subparsers(dest="cmd", required=True)
    d = sub.add_parser("demo", help="run the built-in floating jam (300 floes) and write its outputs")
    d.add_argument("--out", default="out/demo", help="output folder (default out/demo)")
    d.add_argument("--floes", type=int, default=300)
    d.add_argument("--seconds", type=float, default=15.0, help="simulated time [s]")
    d.add_argument("--seed", type=int, default=1)
    d.add_argument("--arch", default="cpu", choices=["cpu", "cuda", "vulkan", "metal", "gpu"])
    d.add_argument("--threads", type=int, default=None)
    d.add_argument("--quiet", action="store_true")
    d.set_defaults(func=_demo)
    b = sub.add_parser("bench", help="floe-steps per second on dense settled packs")
    b.add_argument("--json", action="store_true", help="print one JSON document")
    b.add_argument("--sizes", type=int, nargs="+", default=[4000, 16000])
    b.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    b.add_argument("--kinds", nargs="+", default=["disk", "sphere"], choices=["disk", "sphere"])
    b.add_argument("--steps", type=int, default=300, help="timed steps per case")
    b.add_argument("--settle", type=int, default=300, help="untimed steps before timing")
    b.set_defaults(func=_bench)
    args = p.parse_args(argv)
    try:
        return args.func(args)
    except TiceboomError as e:
        print(f"ticeboom: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("ticeboom: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
