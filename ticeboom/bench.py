"""`ticeboom bench`: floe-steps per second on a dense settled pack.

Each (kind, size, threads) case runs in its own process, because Taichi's
thread count is fixed at ti.init. A case: build (compile time), first step,
settle, then time `steps` steps. Peak memory is the process' max RSS.
"""
import json
import os
import resource
import subprocess
import sys
import time


def run_case(n: int, sphere: bool, steps: int, settle: int, threads: int) -> dict:
    from . import init
    from .packs import dense_pack
    init("cpu", threads=threads)
    t0 = time.perf_counter()
    sim = dense_pack(n, sphere=sphere).build()
    t1 = time.perf_counter()
    sim.advance(1, loads=False)
    t2 = time.perf_counter()
    sim.advance(settle, loads=False)
    r0 = sim.rebuild_count
    t3 = time.perf_counter()
    sim.advance(steps, loads=False)
    t4 = time.perf_counter()
    return dict(kind="sphere" if sphere else "disk", bodies=n, threads=threads, steps=steps,
                build_s=t1 - t0, first_step_s=t2 - t1, step_us=1e6 * (t4 - t3) / steps,
                floe_steps_per_s=n * steps / (t4 - t3), rebuilds=sim.rebuild_count - r0,
                contacts=sim.contact_count(),
                peak_rss_mb=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024)


def main(args) -> int:
    rows = []
    for kind in args.kinds:
        for n in args.sizes:
            for th in args.threads:
                cmd = [sys.executable, "-m", "ticeboom.bench", kind, str(n), str(args.steps),
                       str(args.settle), str(th)]
                out = subprocess.run(cmd, capture_output=True, text=True, env=os.environ | {"TI_LOG_LEVEL": "warn"})
                if out.returncode != 0:
                    print(out.stderr[-2000:], file=sys.stderr)
                    return 1
                row = json.loads(out.stdout.strip().splitlines()[-1])
                rows.append(row)
                if not args.json:
                    print(f"{row['kind']:6s} n={row['bodies']:6d} threads={th}  "
                          f"{row['floe_steps_per_s']:10.3e} floe-steps/s  {row['step_us']:8.1f} us/step  "
                          f"build {row['build_s']:.1f} s  first step {row['first_step_s']:.2f} s  "
                          f"rebuilds {row['rebuilds']}  contacts {row['contacts']}  "
                          f"peak {row['peak_rss_mb']:.0f} MB", flush=True)
    by = {(r["kind"], r["bodies"], r["threads"]): r["floe_steps_per_s"] for r in rows}
    ratios = {f"disk/sphere n={n} t={t}": by[("disk", n, t)] / by[("sphere", n, t)]
              for (k, n, t) in by if k == "disk" and ("sphere", n, t) in by}
    paper = 7e4  # floe-steps/s: 4000 floes, 250,000 steps in 4 h (SPEC)
    result = dict(machine=os.uname().nodename, cpu_count=os.cpu_count(), cases=rows, ratios=ratios,
                  paper_floe_steps_per_s=paper,
                  lammps="not run: LAMMPS comparison is part of issue 7 (not built yet)")
    if args.json:
        print(json.dumps(result, indent=1))
    else:
        for k, v in ratios.items():
            print(f"ratio {k}: {v:.2f}")
        print(f"paper (800 MHz Pentium 3): {paper:.1e} floe-steps/s")
    return 0


if __name__ == "__main__":
    kind, n, steps, settle, th = sys.argv[1:6]
    print(json.dumps(run_case(int(n), kind == "sphere", int(steps), int(settle), int(th))))
