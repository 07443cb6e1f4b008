"""`ticeboom bench`: floe-steps per second on a dense settled pack, against
LAMMPS on the same sphere pack.

Each (kind, size, threads) case runs in its own process, because Taichi's
thread count is fixed at ti.init. A case: build (field allocation and the
rebuild kernel's compile), first step (the step kernel's compile), settle,
then time `steps` steps (``advance(loads=False)``). Peak memory is the
process' max RSS. The LAMMPS reference (ticeboom/tools/lammps_ref.py) runs the
same sphere pack with the same law, dt, skin, settle and timed steps on 1
or 2 MPI processes; it is skipped with a note when `lmp` is not installed.
The two engines alternate run by run (ticeboom, LAMMPS, ticeboom, LAMMPS,
... `repeat` rounds, each a process of one timed run), so that a busy
minute on a shared machine lands on both: the ratio is best over best, with
the smallest and largest of the rounds' own ratios as its spread.

`python -m ticeboom.tools.bench profile KIND N STEPS SETTLE THREADS` times one
case, one kernel launch per step (the profiler sees a fused launch of many
steps as one kernel), with Taichi's kernel profiler (stage 1 contacts, stage 2 motion, list
rebuild, load buffers) against the wall time of `advance` (the rest is the
Python side: one kernel launch and a status read per step). KIND flume uses
the quick rough flume (scenes/quick_rough.toml) with its prefilled floes.

`python -m ticeboom.tools.bench profile-run SCENE RUN_DIR INTERVALS REUSE... [--set
K=V ...]` profiles a real run from its checkpoint (the full paper cases are
only worth profiling mid-run): INTERVALS series intervals per reuse
distance (numerics.reuse_distance, 0 = off), each in its own process.

`python -m ticeboom.tools.bench scaling [THREADS ...]` times an embarrassingly
parallel Taichi kernel on each thread count: the speed-up the machine and
Taichi's thread pool allow at all, to read the engine's own scaling against.
"""
from __future__ import annotations

import json
import math
import os
import platform
import resource
import subprocess
import sys
import time

PAPER_FLOE_STEPS_PER_S = 7e4        # 4000 floes, 250,000 steps in 4 h (800 MHz Pentium 3)
# untimed steps before a case is timed: both packs settled (docs/performance.md,
# "The benchmark"; spheres, 1.3 kg, ring longer than disks, 0.2 kg; a disk
# pack settled only 300 steps still rebuilds its lists 19-27 times in 100
# timed steps, and rebuilds none in 500 after 3,000)
DEFAULT_SETTLE = {"disk": 3000, "sphere": 10000}


def _state_summary(sim) -> dict:
    e = sim.energy()
    x = sim.state()["x"]
    err = e.balance_error
    return dict(z_mean=float(x[:, 2].mean()), ke_translation=e.kinetic_translation,
                ke_rotation=e.kinetic_rotation,
                energy_balance_error=None if math.isnan(err) else err)      # not recorded: null


def bench_pack(n: int, sphere: bool, energy: bool = False):
    """The bench's pack (packs.dense_pack at dt = 1 ms). Spheres run as
    LAMMPS' fix nve/sphere does, without an orientation
    (Numerics.sphere_orientation = False: it enters no force). Like LAMMPS,
    both kinds record no dissipated energy unless `energy`
    (Numerics.energy_bookkeeping; the forces are the same either way)."""
    from ..model.builder import Numerics
    from ..model.packs import dense_pack
    return dense_pack(n, sphere=sphere, numerics=Numerics(dt=1e-3, sphere_orientation=not sphere,
                                                          energy_bookkeeping=energy))


def run_case(n: int, sphere: bool, steps: int, settle: int, threads: int, repeat: int = 1,
             energy: bool = False) -> dict:
    """One case in this process: build, first step, settle, then `repeat`
    consecutive timed runs of `steps` steps; the throughput is that of the
    fastest run (the least disturbed by other load on the machine)."""
    from ..runtime import init
    init("cpu", threads=threads)
    t0 = time.perf_counter()
    sim = bench_pack(n, sphere, energy).build()
    t1 = time.perf_counter()
    sim.advance(1, loads=False)
    t2 = time.perf_counter()
    sim.advance(max(0, settle - 1), loads=False)
    r0 = sim.rebuild_count
    runs = []
    for _ in range(max(1, repeat)):
        t3 = time.perf_counter()
        sim.advance(steps, loads=False)
        runs.append(time.perf_counter() - t3)
    best = min(runs)
    return dict(kind="sphere" if sphere else "disk", bodies=n, threads=threads, steps=steps, settle=settle,
                repeat=len(runs), energy_bookkeeping=energy, build_s=t1 - t0, first_step_s=t2 - t1, step_us=1e6 * best / steps,
                floe_steps_per_s=n * steps / best, floe_steps_per_s_runs=[n * steps / t for t in runs],
                rebuilds=sim.rebuild_count - r0, contacts=sim.contact_count(), **_state_summary(sim),
                peak_rss_mb=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024)


# ---------------------------------------------------------------- profile
def _profile_init(threads: int):
    """ti.init as ticeboom.init does, plus the kernel profiler (own process)."""
    import taichi as ti
    from .. import runtime
    runtime.short_source_positions(os.environ.get("TICEBOOM_SOURCE_EXCERPTS", "0") != "1")
    ti.init(arch=ti.cpu, default_fp=ti.f64, default_ip=ti.i32, log_level=ti.WARN, fast_math=False,
            cpu_max_num_threads=int(threads), kernel_profiler=True, **runtime.compile_options(),
            **runtime.kernel_cache_options())
    runtime._state["arch"] = "x64"
    return ti


def _kernel_records(ti):
    from taichi.lang import impl
    prog = impl.get_runtime().prog
    prog.sync_kernel_profiler()
    prog.update_kernel_profiler()
    return [(r.name, r.kernel_time * 1e-3) for r in prog.get_kernel_profiler_records()]


def _classify(records) -> dict:
    """Seconds per stage. The step kernel's last two parallel loops are stage 1
    (contacts) and stage 2 (motion); its other tasks (status reset, water
    section reset) are 'step, other'."""
    import re
    out = dict(contacts=0.0, motion=0.0, step_other=0.0, rebuild=0.0, loads=0.0, readback=0.0, other=0.0)
    range_tasks = sorted({int(m.group(1)) for name, _ in records
                          if (m := re.match(r"_step_kernel_c\d+_\d+_kernel_(\d+)_range_for", name))})
    c_task, m_task = (range_tasks[-2], range_tasks[-1]) if len(range_tasks) >= 2 else (None, None)
    for name, t in records:
        m = re.match(r"_step_kernel_c\d+_\d+_kernel_(\d+)_", name)
        if m:
            k = int(m.group(1))
            out["contacts" if k == c_task else "motion" if k == m_task else "step_other"] += t
        elif name.startswith(("_rebuild_kernel", "_rebuild_serial_kernel")):
            out["rebuild"] += t
        elif name.startswith("_clear_loads"):
            out["loads"] += t
        elif name.startswith(("tensor_to_ext_arr", "snode_reader", "ext_arr_to_tensor", "snode_writer",
                              "matrix_to_ext_arr")):
            out["readback"] += t
        else:
            out["other"] += t
    return out


def _flume_sim():
    from pathlib import Path
    from ..flume.flume import build_flume
    from ..flume.scenefile import load_case
    path = Path(__file__).resolve().parents[2] / "scenes" / "quick_rough.toml"
    case = load_case(path, {})
    sb, layout = build_flume(case)
    return sb.build(), int(layout.prefilled)


def profile_case(kind: str, n: int, steps: int, settle: int, threads: int) -> dict:
    """Per-stage kernel time of `steps` steps against advance()'s wall time,
    with and without the per-step load buffers (loads=True/False). The
    steps run one launch per step (TICEBOOM_FUSED_STEPS=0, set here: this
    is the profile's own process), since the profiler times a launch of
    many steps (the fused and team steps) as one kernel, without stages."""
    os.environ["TICEBOOM_FUSED_STEPS"] = "0"
    ti = _profile_init(threads)
    if kind == "flume":
        sim, n = _flume_sim()
        loads = True
    else:
        sim = bench_pack(n, kind == "sphere").build()
        loads = False
    sim.advance(max(1, settle), loads=loads)
    res = dict(kind=kind, bodies=n, threads=threads, steps=steps, settle=settle, one_launch_per_step=True)
    for with_loads in ([True, False] if loads else [False, True]):
        ti.profiler.clear_kernel_profiler_info()
        r0 = sim.rebuild_count
        t0 = time.perf_counter()
        sim.advance(steps, loads=with_loads)
        wall = time.perf_counter() - t0
        st = _classify(_kernel_records(ti))
        kern = sum(st.values())
        key = "loads" if with_loads else "no_loads"
        res[key] = dict(wall_s=wall, step_us=1e6 * wall / steps, rebuilds=sim.rebuild_count - r0,
                        stages_s=st, python_s=max(0.0, wall - kern),
                        shares={k: v / wall for k, v in list(st.items()) + [("python", max(0.0, wall - kern))]})
    res["contacts"] = sim.contact_count()
    return res


def _fraction(counts, counts0) -> float:
    """Share of the narrow-phase evaluations taken from the shortcut."""
    fresh, reused = counts[0] - counts0[0], counts[1] - counts0[1]
    return reused / max(1, fresh + reused)


def profile_run(scene: str, run_dir: str, overrides: dict, reuse: float, intervals: int, threads: int = 1) -> dict:
    """Per-stage kernel time of a real run continued from its checkpoint
    (RUN_DIR/checkpoint.h5, written by `ticeboom run` with these overrides):
    `intervals` series intervals (advance + the driver's measurements) in a
    scratch folder, with numerics.reuse_distance = reuse. The checkpoint's
    state is the same for every reuse distance (the shortcut starts afresh).
    One launch per step, as in profile_case."""
    os.environ["TICEBOOM_FUSED_STEPS"] = "0"
    import shutil
    import tempfile
    from pathlib import Path
    import numpy as np
    ti = _profile_init(threads)
    from ..flume.checkpoint import read_checkpoint
    from ..flume.run import FlumeRun
    from ..flume.scenefile import case_to_dict, load_case
    case0 = load_case(scene, overrides)
    case = load_case(scene, {**overrides, "numerics.reuse_distance": reuse})
    scratch = Path(tempfile.mkdtemp(prefix="ticeboom-profile-"))
    try:
        fr = FlumeRun(case, scratch / "run", progress=False, render_final=False)
        arrays, host, _, _ = read_checkpoint(Path(run_dir) / "checkpoint.h5", case_to_dict(case0),
                                             force=True)         # a state to time: any code may have written it
        sim = fr.sim
        sim.restore({k: v for k, v in arrays.items() if k not in sim._REUSE_FIELDS}, host["engine"])
        fr.st, fr.waiting = host["run"], host["waiting"]
        fr.rng.bit_generator.state = host["rng"]
        t_start, active = sim.time, int(sim.active().sum())
        fr.interval(sim.advance(fr.steps_per_row))            # warm-up interval (compile)
        ti.profiler.clear_kernel_profiler_info()
        adv = drv = 0.0
        r0, (f0, u0) = sim.rebuild_count, sim.reuse_counts()
        for _ in range(intervals):
            t0 = time.perf_counter()
            loads = sim.advance(fr.steps_per_row)
            t1 = time.perf_counter()
            fr.interval(loads)
            drv += time.perf_counter() - t1
            adv += t1 - t0
        st = _classify(_kernel_records(ti))
        steps = intervals * fr.steps_per_row
        act = sim.active()
        last = fr.st.rows[-1]
        res = dict(scene=str(scene), run=str(run_dir), t_start_s=t_start, active_bodies=active, threads=threads,
                   reuse_distance=reuse, steps=steps, step_ms=1e3 * adv / steps, driver_ms_per_step=1e3 * drv / steps,
                   stages_ms_per_step={k: 1e3 * v / steps for k, v in st.items()},
                   python_ms_per_step=1e3 * max(0.0, adv - sum(st.values())) / steps,
                   rebuilds=sim.rebuild_count - r0, contacts=sim.contact_count(),
                   reused_fraction=_fraction(sim.reuse_counts(), (f0, u0)),
                   wall_force_N=last["wall_force"], boom_force_N=last["boom_force"],
                   barrier_force_N=last["barrier_force"], x_abs_sum_m=float(np.abs(sim.state()["x"][act]).sum()))
        sim.release()
        return res
    finally:
        shutil.rmtree(scratch, ignore_errors=True)


# ---------------------------------------------------------------- thread scaling
SCALING_WORK = (10, 100, 1000)       # sin() per item: about 0.8, 6 and 50 ms a launch on 1 thread here


def scaling_case(threads: int, n: int = 4000, launches: int = 100) -> dict:
    """Wall time per launch [us] of an embarrassingly parallel kernel (n
    independent items, each `m` sin() calls, m in SCALING_WORK) on
    `threads` Taichi CPU threads: what the machine and Taichi's thread
    pool give, with no memory traffic, atomics or imbalance of ours."""
    import taichi as ti
    ti.init(arch=ti.cpu, cpu_max_num_threads=int(threads), default_fp=ti.f64, log_level=ti.WARN,
            offline_cache=False)
    a = ti.field(ti.f64, shape=n)
    work_per_item = ti.field(ti.i32, shape=())     # a field, not an argument: this module's annotations are strings

    @ti.kernel
    def work():
        for i in range(n):
            acc = 0.0
            for k in range(work_per_item[None]):
                acc += ti.sin(i * 1e-3 + k * 1e-3)
            a[i] = acc

    out = {}
    for m in SCALING_WORK:
        work_per_item[None] = m
        work()
        ti.sync()
        t0 = time.perf_counter()
        for _ in range(launches):
            work()
        ti.sync()
        out[str(m)] = 1e6 * (time.perf_counter() - t0) / launches
    return dict(threads=int(threads), us_per_launch=out)


def scaling(threads=(1, 2), launches: int = 100) -> dict:
    """scaling_case for each thread count (each in its own process, one
    after the other) and the speed-up over the first, measured in this run."""
    rows = []
    for th in threads:
        cmd = [sys.executable, "-c", "import json, sys; from ticeboom.tools.bench import scaling_case; "
               "print(json.dumps(scaling_case(int(sys.argv[1]), launches=int(sys.argv[2]))))", str(th), str(launches)]
        p = subprocess.run(cmd, capture_output=True, text=True)
        if p.returncode:
            raise RuntimeError(p.stderr[-2000:])
        rows.append(json.loads(p.stdout.strip().splitlines()[-1]))
    base = rows[0]["us_per_launch"]
    return dict(machine=machine_info(), cases=rows,
                speedup={str(r["threads"]): {m: base[m] / r["us_per_launch"][m] for m in base} for r in rows})


# ---------------------------------------------------------------- driver
def machine_info() -> dict:
    cpu = "unknown"
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        cpu = platform.processor() or "unknown"
    import taichi
    return dict(node=os.uname().nodename, cpu=cpu, cpu_count=os.cpu_count(), os=platform.platform(),
                python=platform.python_version(), taichi=".".join(map(str, taichi.__version__)))


def _subprocess_case(kind, n, steps, settle, th, repeat=1, cold=False, energy=False) -> dict:
    cmd = [sys.executable, "-m", "ticeboom.tools.bench", kind, str(n), str(steps), str(settle), str(th), str(repeat),
           str(int(energy))]
    env = os.environ | {"TI_LOG_LEVEL": "warn"} | ({"TI_OFFLINE_CACHE": "0", "TICEBOOM_KERNEL_CACHE": "0"} if cold else {})
    out = subprocess.run(cmd, capture_output=True, text=True, env=env)
    if out.returncode != 0:
        raise RuntimeError(f"bench case {kind} n={n} threads={th} failed:\n{out.stderr[-2000:]}")
    row = json.loads(out.stdout.strip().splitlines()[-1])
    row["load_avg_1min"] = os.getloadavg()[0]
    return row


def paired_rounds(n, th, steps, settle, rounds, lmp, cold=False, energy=False, log=print) -> tuple[dict, dict]:
    """ticeboom's sphere case and LAMMPS on the same pack, alternated run by
    run (A B A B ..., `rounds` of each, one timed run a process), so that the
    machine's load falls on both engines alike. Returns the fastest ticeboom
    row and the fastest LAMMPS row; each carries every round's rate
    (`round_rates`), the LAMMPS row also each round's ratio ticeboom / LAMMPS
    (`round_ratios`). A LAMMPS failure is a RuntimeError."""
    from .lammps_ref import run_lammps
    srows, lrs = [], []
    for k in range(max(1, rounds)):
        srows.append(_subprocess_case("sphere", n, steps, settle, th, 1, cold, energy))
        try:
            lr = run_lammps(n, steps, settle, procs=th, lmp=lmp, repeat=1)
        except (FileNotFoundError, subprocess.SubprocessError) as e:
            raise RuntimeError(f"LAMMPS n={n} procs={th} failed: {str(e)[-1000:]}") from e
        lr["load_avg_1min"] = os.getloadavg()[0]
        lrs.append(lr)
        log(f"round {k + 1}: ticeboom {srows[-1]['floe_steps_per_s']:10.3e}  LAMMPS "
            f"{lr['particle_steps_per_s']:10.3e} particle-steps/s  (n={n}, {th} thread(s))")
    best_s = dict(max(srows, key=lambda r: r["floe_steps_per_s"]), round_rates=[r["floe_steps_per_s"] for r in srows])
    best_l = dict(max(lrs, key=lambda r: r["particle_steps_per_s"]),
                  round_rates=[r["particle_steps_per_s"] for r in lrs],
                  round_ratios=[s["floe_steps_per_s"] / r["particle_steps_per_s"] for s, r in zip(srows, lrs)])
    return best_s, best_l


def lammps_note(want) -> tuple[str | None, str | None]:
    """(path of lmp or None, note when the comparison is skipped)."""
    if want is False:
        return None, "skipped: --no-lammps"
    from .lammps_ref import lammps_binary
    lmp = lammps_binary()
    if lmp is None:
        return None, ("skipped: LAMMPS not installed (`lmp` not on PATH; Debian: apt-get install lammps); "
                      "the sphere-mode comparison needs it")
    return lmp, None


def main(args) -> int:
    if getattr(args, "flume", None):
        from .bench_flume import main as flume_main
        return flume_main(args)
    steps, json_out = args.steps, args.json
    repeat = getattr(args, "repeat", 1) or 1
    cold = bool(getattr(args, "cold", False))
    energy = bool(getattr(args, "energy_bookkeeping", False))
    kinds = list(args.kinds)
    settle = {k: (args.settle if args.settle is not None else DEFAULT_SETTLE[k]) for k in ("disk", "sphere")}
    lmp, note = lammps_note(getattr(args, "lammps", None))
    rows, lrows = [], []
    log = (lambda *a: print(*a, file=sys.stderr, flush=True)) if json_out else (lambda *a: print(*a, flush=True))
    for n in args.sizes:
        for th in args.threads:
            for kind in kinds:
                try:
                    if kind == "sphere" and lmp:
                        row, lr = paired_rounds(n, th, steps, settle["sphere"], repeat, lmp, cold, energy, log)
                        lrows.append(lr)
                    else:
                        row = _subprocess_case(kind, n, steps, settle[kind], th, repeat, cold, energy)
                except RuntimeError as e:
                    print(e, file=sys.stderr)
                    return 1
                rows.append(row)
                log(f"{row['kind']:6s} n={n:6d} threads={th}  {row['floe_steps_per_s']:10.3e} floe-steps/s  "
                    f"{row['step_us']:9.1f} us/step  build {row['build_s']:.1f} s  first step "
                    f"{row['first_step_s']:.2f} s  rebuilds {row['rebuilds']}  contacts {row['contacts']}  "
                    f"peak {row['peak_rss_mb']:.0f} MB")
    by = {(r["kind"], r["bodies"], r["threads"]): r for r in rows}
    disk_sphere = {f"n={n} t={t}": by[("disk", n, t)]["floe_steps_per_s"] / by[("sphere", n, t)]["floe_steps_per_s"]
                   for (k, n, t) in by if k == "disk" and ("sphere", n, t) in by}
    vs_lammps, physics, spread = {}, {}, {}
    for lr in lrows:
        s = by.get(("sphere", lr["bodies"], lr["threads"]))
        if s is None or "error" in lr:
            continue
        key = f"n={lr['bodies']} t={lr['threads']}"
        vs_lammps[key] = s["floe_steps_per_s"] / lr["particle_steps_per_s"]
        spread[key] = dict(best_over_best=vs_lammps[key], rounds=len(lr["round_ratios"]),
                           round_min=min(lr["round_ratios"]), round_max=max(lr["round_ratios"]))
        physics[key] = dict(z_mean_ticeboom=s["z_mean"], z_mean_lammps=lr["z_mean"],
                            ke_translation_ticeboom=s["ke_translation"], ke_translation_lammps=lr["ke_translation"],
                            ke_rotation_ticeboom=s["ke_rotation"], ke_rotation_lammps=lr["ke_rotation"],
                            rebuilds_ticeboom=s["rebuilds"], neighbor_builds_lammps=lr["neighbor_builds"])
    result = dict(machine=machine_info(), steps=steps, repeat=repeat, settle=settle, energy_bookkeeping=energy,
                  offline_cache=("off (cold compile)" if cold or os.environ.get("TICEBOOM_KERNEL_CACHE", "1") == "0"
                                 else "on (first step may load cached kernels)"), cases=rows,
                  lammps=lrows if lmp else note,
                  ratios=dict(disk_over_sphere=disk_sphere, ticeboom_sphere_over_lammps=vs_lammps,
                              ticeboom_sphere_over_lammps_spread=spread),
                  physics_check=physics, paper_floe_steps_per_s=PAPER_FLOE_STEPS_PER_S,
                  notes=["floe-steps/s = bodies x timed steps / wall time of advance(steps, loads=False); "
                         "the fastest of `repeat` consecutive timed runs; spheres with LAMMPS: the fastest of "
                         "`repeat` rounds alternating the engines (one process and one timed run each), "
                         "with the rounds' own ratios as the spread",
                         "LAMMPS: same pack, law, dt, skin, settle and timed steps; gamma_n = eta/m_eff",
                         "energy_bookkeeping false (the default, as LAMMPS): ticeboom records no dissipated "
                         "energy (Numerics.energy_bookkeeping), which changes no force; --energy-bookkeeping "
                         "times it on",
                         "the machine is shared: compare numbers of one run only"])
    if lmp is None:
        result["lammps_note"] = note
    if json_out:
        print(json.dumps(result, indent=1))
    else:
        if note:
            print(f"LAMMPS: {note}")
        for k, v in disk_sphere.items():
            print(f"disk/sphere {k}: {v:.3f}")
        for k, v in vs_lammps.items():
            sp = spread[k]
            print(f"ticeboom/LAMMPS (spheres) {k}: {v:.3f} (best over best; rounds {sp['round_min']:.3f}-"
                  f"{sp['round_max']:.3f}, {sp['rounds']} alternated)")
        print(f"paper (800 MHz Pentium 3): {PAPER_FLOE_STEPS_PER_S:.1e} floe-steps/s")
    return 0


def markdown(result: dict) -> str:
    """Tables of a `ticeboom bench --json` result: throughput per case, the
    LAMMPS reference and the ratios (floe-steps/s)."""
    by = {(r["kind"], r["bodies"], r["threads"]): r for r in result["cases"]}
    lam = {(r["bodies"], r["threads"]): r for r in result["lammps"]} if isinstance(result["lammps"], list) else {}
    keys = sorted({(n, t) for (_, n, t) in by} | set(lam))
    head = ("| bodies | threads | disks [floe-steps/s] | spheres [floe-steps/s] | LAMMPS spheres [particle-steps/s] "
            "| disk / sphere | ticeboom / LAMMPS (spheres) | rebuilds disk / sphere / LAMMPS | paper [floe-steps/s] |")
    lines = [head, "|" + "---|" * 9]
    fmt = lambda v: "-" if v is None else f"{v:.3g}"  # noqa: E731
    for n, t in keys:
        d, s, lr = by.get(("disk", n, t)), by.get(("sphere", n, t)), lam.get((n, t))
        dv = d["floe_steps_per_s"] if d else None
        sv = s["floe_steps_per_s"] if s else None
        lv = lr.get("particle_steps_per_s") if lr else None
        rr = lr.get("round_ratios") if lr else None
        ratio = (f"{fmt(sv / lv)} ({fmt(min(rr))}-{fmt(max(rr))}, {len(rr)} rounds)" if sv and lv and rr
                 else fmt(sv / lv) if sv and lv else "-")
        lines.append(f"| {n} | {t} | {fmt(dv)} | {fmt(sv)} | {fmt(lv)} | "
                     f"{fmt(dv / sv) if dv and sv else '-'} | {ratio} | "
                     f"{d['rebuilds'] if d else '-'} / {s['rebuilds'] if s else '-'} / "
                     f"{lr.get('neighbor_builds', '-') if lr else '-'} | "
                     f"{fmt(result['paper_floe_steps_per_s']) if n == 4000 else ''} |")
    lines += ["", "| kind | bodies | threads | build [s] | first step (compile) [s] | us / step | peak RSS [MB] |",
              "|---|---|---|---|---|---|---|"]
    for (k, n, t), r in sorted(by.items()):
        lines.append(f"| {k} | {n} | {t} | {r['build_s']:.1f} | {r['first_step_s']:.1f} | {r['step_us']:.0f} | "
                     f"{r['peak_rss_mb']:.0f} |")
    if result.get("physics_check"):
        lines += ["", "| case | mean height ticeboom / LAMMPS [m] | translational KE ticeboom / LAMMPS [J] "
                  "| rotational KE ticeboom / LAMMPS [J] |", "|---|---|---|---|"]
        for k, p in result["physics_check"].items():
            lines.append(f"| {k} | {p['z_mean_ticeboom']:.5f} / {p['z_mean_lammps']:.5f} | "
                         f"{p['ke_translation_ticeboom']:.3g} / {p['ke_translation_lammps']:.3g} | "
                         f"{p['ke_rotation_ticeboom']:.3g} / {p['ke_rotation_lammps']:.3g} |")
    return "\n".join(lines)


_USAGE = """usage (developer entry points; the user command is `ticeboom bench`):
  python -m ticeboom.tools.bench table BENCH.json
  python -m ticeboom.tools.bench profile-run SCENE RUN_DIR INTERVALS REUSE [REUSE ...] [--set KEY=VALUE ...]
  python -m ticeboom.tools.bench profile KIND N STEPS SETTLE THREADS
  python -m ticeboom.tools.bench scaling [THREADS ...]                     (default 1 2)
  python -m ticeboom.tools.bench KIND N STEPS SETTLE THREADS [REPEAT [ENERGY]]   (KIND: disk | sphere; ENERGY 0 | 1)"""


def _main(argv):
    nargs = {"table": 1, "profile": 5}
    if not argv or argv[0] in ("-h", "--help"):
        sys.exit(_USAGE)
    if argv[0] in nargs and len(argv) - 1 != nargs[argv[0]]:
        sys.exit(f"{argv[0]}: expected {nargs[argv[0]]} arguments, got {len(argv) - 1}\n{_USAGE}")
    if argv[0] == "profile-run" and len([a for i, a in enumerate(argv[1:]) if a != "--set"
                                         and (i == 0 or argv[i] != "--set")]) < 4:
        sys.exit(f"profile-run: expected SCENE RUN_DIR INTERVALS REUSE...\n{_USAGE}")
    if argv[0] == "scaling" and not all(a.isdigit() and int(a) > 0 for a in argv[1:]):
        sys.exit(f"scaling: thread counts are positive integers, got {argv[1:]}\n{_USAGE}")
    if argv[0] not in ("table", "profile", "profile-run", "scaling") and (argv[0] not in ("disk", "sphere")
                                                                or len(argv) not in (5, 6, 7)):
        sys.exit(_USAGE)


if __name__ == "__main__":
    _main(sys.argv[1:])
    if sys.argv[1] == "table":
        with open(sys.argv[2]) as f:
            print(markdown(json.load(f)))
        sys.exit(0)
    if sys.argv[1] == "scaling":
        print(json.dumps(scaling(tuple(int(a) for a in sys.argv[2:]) or (1, 2)), indent=1))
        sys.exit(0)
    if sys.argv[1] == "profile-run":
        # python -m ticeboom.tools.bench profile-run SCENE RUN_DIR INTERVALS REUSE [REUSE ...] [--set K=V ...]
        argv = sys.argv[2:]
        sets = [argv[i + 1] for i, a in enumerate(argv) if a == "--set"]
        pos = [a for i, a in enumerate(argv) if a != "--set" and (i == 0 or argv[i - 1] != "--set")]
        scene, run_dir, intervals, reuses = pos[0], pos[1], int(pos[2]), pos[3:]
        out = []
        for r in reuses:                      # each in its own process: a fresh profiler and compile
            cmd = [sys.executable, "-c", "import json, sys; from ticeboom.tools.bench import profile_run; "
                   "from ticeboom.flume.scenefile import parse_overrides; a = json.loads(sys.argv[1]); "
                   "print(json.dumps(profile_run(a[0], a[1], parse_overrides(a[2]), a[3], a[4])))",
                   json.dumps([scene, run_dir, sets, float(r), intervals])]
            p = subprocess.run(cmd, capture_output=True, text=True)
            if p.returncode:
                sys.exit(p.stderr[-2000:])
            out.append(json.loads(p.stdout.strip().splitlines()[-1]))
            print(f"reuse {r}: {out[-1]['step_ms']:.2f} ms/step", file=sys.stderr)
        print(json.dumps(out, indent=1))
        sys.exit(0)
    if sys.argv[1] == "profile":
        kind, n, steps, settle, th = sys.argv[2:7]
        print(json.dumps(profile_case(kind, int(n), int(steps), int(settle), int(th))))
    else:
        kind, n, steps, settle, th = sys.argv[1:6]
        rep = int(sys.argv[6]) if len(sys.argv) > 6 else 1
        energy = len(sys.argv) > 7 and sys.argv[7] == "1"
        print(json.dumps(run_case(int(n), kind == "sphere", int(steps), int(settle), int(th), rep, energy)))
