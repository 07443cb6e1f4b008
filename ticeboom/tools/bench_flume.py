"""`ticeboom bench --flume SCENE`: a fed flume run timed as a user runs it.

The scene runs twice, each time in its own process (`ticeboom run SCENE
--threads T --no-render`) with a private, initially empty Taichi kernel
cache: the first run compiles every kernel (cold, compile included), the
second loads them (cached). Each run reports its wall time, the simulated
time, their ratio (simulated seconds per wall second: above 1 is faster
than real time), the floes fed, the outcome and summary.json's wall time
by stage (`wall_time_by_stage_s`: where the time went), and the compile
apart from the noise (compile_split). With `span` each
phase is capped at that many simulated seconds (run.phase1_max,
run.phase2_max), for a shorter measurement of the same scene.
"""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

KEEP = ("sim_time_s", "wall_time_s", "floes_fed", "floe_count", "boom_held", "stop_reason", "steps", "dt_s",
        "boom_force_N", "wall_force_N", "wall_time_by_stage_s")


def run_once(scene: str, threads: int, cache: Path, out: Path, span: float | None = None) -> dict:
    """One `ticeboom run` of scene in its own process with the kernel cache
    in `cache` [folder]; returns the summary's timing and outcome keys and
    `process_wall_s` (the process from start to exit, imports included) [s]."""
    cmd = [sys.executable, "-m", "ticeboom.cli", "run", str(scene), "--out", str(out), "--threads", str(threads),
           "--no-render", "--overwrite", "-q"]
    if span is not None:
        cmd += ["--set", f"run.phase1_max={span}", "--set", f"run.phase2_max={span}"]
    env = os.environ | {"TI_OFFLINE_CACHE_FILE_PATH": str(cache), "TICEBOOM_KERNEL_CACHE": "1",
                        "TI_LOG_LEVEL": "warn"}
    t0 = time.perf_counter()
    p = subprocess.run(cmd, capture_output=True, text=True, env=env)
    wall = time.perf_counter() - t0
    if p.returncode != 0:
        raise RuntimeError(f"bench flume: `{' '.join(cmd[2:])}` failed:\n{p.stderr[-2000:]}")
    s = json.loads((out / "summary.json").read_text())
    row = {k: s.get(k) for k in KEEP}
    row.update(process_wall_s=wall, sim_s_per_s=s["sim_time_s"] / s["wall_time_s"],
               load_avg_1min=os.getloadavg()[0])
    return row


def compile_split(rows: dict) -> dict:
    """What the cold run's compile cost, apart from the machine's noise. A
    run's kernels compile at their first launch, nearly all in its first
    output interval (the copy kernels of the first feed and checkpoint
    later: about 2 s in the fed smooth 0.053 case, docs/performance.md), so
    compile_s is the first interval's engine time cold minus cached [s], a
    little under the whole compile; rest_cold_over_cached is the rest of
    the two runs' wall times in ratio, 1 but for the machine's noise and
    those later compiles."""
    first = {k: r["wall_time_by_stage_s"]["first_interval"]["engine_s"] for k, r in rows.items()}
    rest = {k: r["wall_time_s"] - first[k] for k, r in rows.items()}
    return dict(compile_s=first["cold"] - first["cached"],
                rest_cold_over_cached=rest["cold"] / rest["cached"])


def bench_flume(scene: str, threads: int = 2, span: float | None = None, log=print) -> dict:
    """The scene run cold (empty kernel cache) and cached, one process each."""
    tmp = Path(tempfile.mkdtemp(prefix="ticeboom-bench-flume-"))
    try:
        rows = {}
        for label in ("cold", "cached"):
            r = run_once(scene, threads, tmp / "kernels", tmp / label, span)
            rows[label] = r
            log(f"flume {Path(scene).stem} {label:6s} threads={threads}: {r['sim_time_s']:.1f} s simulated in "
                f"{r['wall_time_s']:.1f} s ({r['sim_s_per_s']:.2f} sim-s/s), {r['floes_fed']} floes fed, "
                f"{r['stop_reason']}")
        return dict(scene=str(scene), threads=threads, span_s=span, runs=rows, **compile_split(rows))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def main(args) -> int:
    from .bench import machine_info
    th = max(args.threads)
    try:
        res = bench_flume(args.flume, th, args.flume_span,
                          log=(lambda *a: print(*a, file=sys.stderr, flush=True)) if args.json else print)
    except RuntimeError as e:
        print(e, file=sys.stderr)
        return 1
    res["machine"] = machine_info()
    if args.json:
        print(json.dumps(res, indent=1))
    else:
        print(f"compile (first interval, cold - cached): {res['compile_s']:.1f} s; "
              f"the rest of the run cold / cached: {res['rest_cold_over_cached']:.2f}")
    return 0
