"""Command line: `ticeboom demo`, `run`, `scenes`, `table4`, `sweep`, `analyze`, `table5`, `covers`, `render`, `export-vtk`,
`bench`, `stability`, `layer-strength`, `scale`; `ticeboom --version`. Every command takes -v, --quiet and --log-level
(ticeboom.io.progress.setup_logging)."""
import argparse
import json
import sys
from pathlib import Path

from .errors import ContactOverflowError, InstabilityError, TiceboomError
from .io.progress import LEVELS, setup_logging


def _demo(args) -> int:
    from . import init
    from .tools.demo import run_demo
    init(args.arch, threads=args.threads)
    summary = run_demo(Path(args.out), floes=args.floes, seconds=args.seconds, seed=args.seed,
                       progress=not args.quiet)
    print(json.dumps(summary, indent=1))
    return 0


def _run(args) -> int:
    from . import init
    from .flume.run import run_scene_file
    from .flume.scenefile import parse_overrides
    from .flume.scenefile import load_case
    over = parse_overrides(args.set)
    case = load_case(args.scene, over)                     # validate before starting Taichi
    init(args.arch, threads=args.threads or case.numerics.threads or None)
    out = Path(args.out) if args.out else Path("runs") / case.name
    summary = run_scene_file(args.scene, out, over, progress=not args.quiet, render_final=not args.no_render,
                             resume=args.resume, overwrite=args.overwrite, wall_limit=args.wall_limit,
                             force_resume=args.force_resume)
    print(json.dumps(summary, indent=1))
    return 130 if summary["stop_reason"].startswith("interrupted") else 0


def _scenes(args) -> int:
    import tomllib

    from .flume.scenefile import builtin_scenes, scenes_dir
    d = scenes_dir()
    print(f"built-in scenes ({d}):")
    for name in builtin_scenes():
        desc = tomllib.loads((d / f"{name}.toml").read_text()).get("description", "")
        print(f"  {name:24s} {' '.join(str(desc).split())[:90]}")
    return 0


def _table4(args) -> int:
    from .analysis.table4 import main as table4_main
    return table4_main(args)


def _sweep(args) -> int:
    from .tools.sweep import main as sweep_main
    return sweep_main(args)


def _cluster_args(p):
    """--scheduler, --workers, --retries: where the runs of a sweep go (ticeboom/tools/sweep.py)."""
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="an existing Dask scheduler, e.g. tcp://host:8786 (default: a local cluster)")
    p.add_argument("--workers", type=int, default=None,
                   help="local worker processes (default: cores // Taichi threads per worker)")
    p.add_argument("--retries", type=int, default=2, help="retries of a crashed run or dead worker (default 2)")


def _covers(args) -> int:
    from .analysis.covers import covers_main
    return covers_main(args)


def _resting(args) -> int:
    from .analysis.resting import resting_main
    return resting_main(args)


def _analyze(args) -> int:
    from .analysis.jamtheory import analyze_run
    j = analyze_run(args.run, args.out)
    print(json.dumps({k: getattr(j, k) for k in ("K1", "mu", "mu1", "f_max_star", "x_max_star", "tau_Pa",
                                                 "edge_x_m", "head_x_m")}, indent=1))
    return 0


def _table5(args) -> int:
    from .analysis.jamtheory import table5_main
    return table5_main(args)


def _render(args) -> int:
    from .io.render import render_run
    t_range = None if args.t0 is None and args.t1 is None else (args.t0 or 0.0, args.t1 if args.t1 is not None
                                                                 else float("inf"))
    paths = render_run(args.run, args.out, view=args.view, color_by=args.color, t_range=t_range, every=args.every,
                       size=tuple(args.size), movie=args.movie, labels=set(args.label) if args.label else None)
    print(f"{len(paths)} frames" + (f" in {paths[0].parent}" if paths else "") + (f"; movie {args.movie}"
                                                                                   if args.movie else ""))
    return 0


def _export_vtk(args) -> int:
    from .io.vtk_export import export_vtk
    print(export_vtk(args.run, args.out))
    return 0


def _bench(args) -> int:
    from .tools.bench import main as bench_main
    return bench_main(args)


def _stability(args) -> int:
    from .tools.stability import main as stability_main
    return stability_main(args)


def _scale(args) -> int:
    from .flume.scaling import scale_scene_file
    case = scale_scene_file(args.scene, args.factor, args.out, name=args.name)
    print(f"{args.out}: {case.name}, Froude-scaled by {args.factor:g} (length_scale {case.length_scale:g}, "
          f"dt {case.numerics.dt:g} s)")
    return 0


def strength_cases(args) -> list:
    """The layer-strength cases of `ticeboom layer-strength` ARGS: one per
    water speed and seed, each option not given at StrengthCase's default."""
    from .flume.layer_strength import StrengthCase
    opts = {k: getattr(args, k) for k in ("cd", "width", "length", "edge_rule", "ice_edge", "ice_flat", "kt_ratio",
                                          "drag_point", "tilt", "heave", "seconds", "dt")}
    opts = {k: v for k, v in opts.items() if v is not None}
    if args.ice:
        from .flume.scenefile import parse_overrides
        opts["ice"] = tuple(parse_overrides(args.ice).items())
    return [StrengthCase(vw=vw, seed=seed, **opts) for vw in args.vw for seed in args.seeds]


def _layer_strength(args) -> int:
    from . import init
    from .flume.layer_strength import run_strength
    init(args.arch, threads=args.threads or 1)
    rows = []
    for c in strength_cases(args):
        r = run_strength(c)
        rows.append(r.as_dict())
        print(f"f = {c.load_per_width:6.2f} N/m (Vw {c.vw:.3f} m/s) seed {c.seed}: {r.off_layer:3d} of {r.floes} "
              f"floes off the layer ({r.above} above, {r.below} below), H {1000 * r.H:.1f} mm, "
              f"length {r.final_length:.2f} m" + ("; off the layer by diameter (mm): " + ", ".join(
                  f"{1000 * d:.0f}: {k}" for d, k in r.off_layer_diameters) if len(c.sizes().d) > 1 and
                  r.off_layer_diameters else ""), flush=True)
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(json.dumps(rows, indent=1))
    return 0


def _backend_args(p, threads_help: str = "CPU threads for Taichi (default: all cores)"):
    """--arch, --threads: shared by the commands that run Taichi."""
    p.add_argument("--arch", default="cpu", choices=["cpu", "cuda", "vulkan", "metal", "gpu"],
                   help="Taichi backend (default cpu); a backend this machine lacks is an error")
    p.add_argument("--threads", type=int, default=None, help=threads_help)


def _log_args(p):
    """-v, --quiet, --log-level: on every command."""
    p.add_argument("-v", "--verbose", action="count", default=0, help="more messages (debug level)")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress report; warnings and errors only")
    p.add_argument("--log-level", default=None, choices=LEVELS,
                   help="message level (overrides -v and --quiet; default info)")


def build_parser() -> argparse.ArgumentParser:
    """The `ticeboom` command line: one subcommand per task."""
    from . import __version__
    p = argparse.ArgumentParser(prog="ticeboom", description="3-D DEM of river ice booms (Hopkins & Tuthill 2002)")
    p.add_argument("--version", action="version", version=f"ticeboom {__version__}")
    sub = p.add_subparsers(dest="cmd", required=True)
    d = sub.add_parser("demo", help="run the built-in floating jam (300 floes) and write its outputs")
    d.add_argument("--out", default="out/demo", help="output folder (default out/demo)")
    d.add_argument("--floes", type=int, default=300, help="number of floes (default 300)")
    d.add_argument("--seconds", type=float, default=15.0, help="simulated time [s]")
    d.add_argument("--seed", type=int, default=1, help="random seed of the floes' placement (default 1)")
    _backend_args(d)
    d.set_defaults(func=_demo)
    r = sub.add_parser("run", help="run a scene file (e.g. scenes/quick_rough.toml): run.h5, summary.json, forces.png")
    r.add_argument("scene", help="scene file (.toml) or a built-in scene's name, e.g. quick_rough "
                   "(`ticeboom scenes` lists them)")
    r.add_argument("--out", default=None, help="output folder (default runs/<scene name>)")
    r.add_argument("--set", action="append", metavar="KEY=VALUE",
                   help="override a scene value, e.g. --set seed=2 --set numerics.dt=2e-3")
    r.add_argument("--no-render", action="store_true", help="skip the final Fig. 3 frame")
    r.add_argument("--resume", action="store_true",
                   help="continue the run in --out from its last checkpoint (bit for bit the uninterrupted run)")
    r.add_argument("--force-resume", action="store_true",
                   help="with --resume: continue a checkpoint written by other code (a changed ticeboom)")
    r.add_argument("--overwrite", action="store_true", help="replace a run already in --out")
    r.add_argument("--wall-limit", type=float, default=None, metavar="SECONDS",
                   help="stop cleanly with a checkpoint after this much wall time (resume with --resume)")
    _backend_args(r, "CPU threads for Taichi (default: numerics.threads of the scene, else all cores)")
    r.set_defaults(func=_run)
    t4 = sub.add_parser("table4", help="run the paper's cases and write the Table 4 comparison")
    t4.add_argument("--scenes", default=None, help="folder with crrel_*.toml (default: the built-in scenes)")
    t4.add_argument("--cases", nargs="+", default=None, help="case names (default: all crrel_* files)")
    t4.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3], help="replicates (default 1 2 3)")
    t4.add_argument("--runs", nargs="+", default=["runs/table4"],
                    help="folder(s) of runs: new runs go to the first; each folder gives its own rows")
    t4.add_argument("--out", default=None, help="where table4.csv/.md go (default: the first --runs folder)")
    t4.add_argument("--set", action="append", metavar="KEY=VALUE", help="override values in every case")
    t4.add_argument("--collect-only", action="store_true",
                    help="do not run: build the table from the summaries already in --runs")
    _backend_args(t4, "Taichi threads in each worker process (default 1)")
    _cluster_args(t4)
    t4.set_defaults(func=_table4)
    sw = sub.add_parser("sweep", help="run every combination of a sweep file on Dask workers: DIR/<run>/, "
                        "DIR/sweep.csv, DIR/sweep.md")
    sw.add_argument("sweep", help="sweep file (.toml) or a built-in sweep's name, e.g. sweeps/quick_vw2")
    sw.add_argument("--out", required=True, help="output folder: one folder per run, sweep.csv, sweep.md")
    sw.add_argument("--threads-per-worker", type=int, default=None,
                    help="Taichi threads in each worker process (default 1; also --threads)")
    sw.add_argument("--collect-only", action="store_true", help="do not run: rebuild the tables from DIR")
    sw.add_argument("--set", action="append", metavar="KEY=VALUE",
                    help="override a scene value in every run (joins the sweep file's [set])")
    sw.add_argument("--plot", action="append", metavar="OUTPUT:PARAM",
                    help="also draw OUTPUT against PARAM, e.g. boom_force_N:water.vw2 (DIR/plot_*.png)")
    _backend_args(sw, "Taichi threads in each worker process, as --threads-per-worker")
    _cluster_args(sw)
    sw.set_defaults(func=_sweep)
    sc = sub.add_parser("scenes", help="list the built-in scenes (names for `ticeboom run NAME`) and their folder")
    sc.set_defaults(func=_scenes)
    a = sub.add_parser("analyze", help="ice-jam theory of a finished run: jam_theory.json, fig8.png, fig9.png")
    a.add_argument("run", help="run folder (or its run.h5)")
    a.add_argument("--out", default=None, help="output folder (default: the run folder)")
    a.set_defaults(func=_analyze)
    t5 = sub.add_parser("table5", help="jam theory of the runs in --runs beside the paper's Table 5")
    t5.add_argument("--runs", nargs="+", default=["runs/table4"],
                    help="folders of RUN/<case>/seed<k> runs (several: e.g. a set run with changed physics)")
    t5.add_argument("--out", default=None, help="where table5.csv/.md go (default: the first --runs folder)")
    t5.add_argument("--scenes", default=None,
                    help="scene files the 'changed' column compares each run with (default: the built-in scenes; a case "
                         "without a file there is compared with the scene text the run stored)")
    t5.set_defaults(func=_table5)
    cv = sub.add_parser("covers", help="the Phase 1 covers of the runs in --runs as the experiments measured them: "
                                       "floes, area fraction, thickness at 1.22 m stations -> phase1.csv/.md")
    cv.add_argument("--runs", nargs="+", required=True, help="folders of RUN/<case>/seed<k> runs")
    cv.add_argument("--out", required=True, help="where phase1.csv/.md go")
    cv.set_defaults(func=_covers)
    rs = sub.add_parser("resting", help="the share of each phase's floe time spent below given speeds "
                                        "(how much of the ice is at rest; what sleeping floes could save)")
    rs.add_argument("runs", nargs="+", help="run folders (or their run.h5)")
    rs.add_argument("--speeds", type=float, nargs="+", default=[2e-4, 5e-4, 1e-3],
                    help="speeds [m/s] (default 2e-4 5e-4 1e-3)")
    rs.add_argument("--json", default=None, help="also write the shares as this JSON file")
    rs.set_defaults(func=_resting)
    rd = sub.add_parser("render", help="offscreen frames (and a movie) of a run's snapshots, like the paper's Fig. 3")
    rd.add_argument("run", help="run folder (or its run.h5)")
    rd.add_argument("--out", default=None, help="frame folder (default RUN/frames)")
    rd.add_argument("--view", default="fig3", choices=["fig3", "plan", "side"],
                    help="camera: the paper's Fig. 3 perspective, plan from above, side elevation (default fig3)")
    rd.add_argument("--color", default="height", choices=["height", "speed", "load"],
                    help="what colours the floes (load: contact forces, key snapshots only)")
    rd.add_argument("--t0", type=float, default=None, help="first time [s]")
    rd.add_argument("--t1", type=float, default=None, help="last time [s]")
    rd.add_argument("--every", type=int, default=1, help="every k-th snapshot")
    rd.add_argument("--size", type=int, nargs=2, default=[1280, 720], metavar=("W", "H"),
                    help="frame size in pixels (default 1280 720)")
    rd.add_argument("--movie", default=None, help="also write this .mp4")
    rd.add_argument("--label", action="append", help="only snapshots with this label, e.g. 'end of run'")
    rd.set_defaults(func=_render)
    ev = sub.add_parser("export-vtk", help="ParaView time series of a run: floes as disks, logs as capsules, "
                        "contacts as lines with their force (.vtp files, run.pvd and one .pvd per kind)")
    ev.add_argument("run", help="run folder (or its run.h5)")
    ev.add_argument("--out", default=None, help="folder (default RUN/vtk)")
    ev.set_defaults(func=_export_vtk)
    b = sub.add_parser("bench", help="floe-steps per second on dense settled packs")
    b.add_argument("--json", action="store_true", help="print one JSON document")
    b.add_argument("--sizes", type=int, nargs="+", default=[1000, 4000, 16000], help="bodies (64000 is slow)")
    b.add_argument("--threads", type=int, nargs="+", default=[1, 2], help="thread counts to time (default 1 2)")
    b.add_argument("--kinds", nargs="+", default=["disk", "sphere"], choices=["disk", "sphere"],
                   help="body shapes of the packs (default both)")
    b.add_argument("--steps", type=int, default=300, help="timed steps per case")
    b.add_argument("--settle", type=int, default=None,
                   help="untimed steps before timing (default: disks 3000, spheres 10000)")
    b.add_argument("--repeat", type=int, default=1, help="timed runs per case; the fastest counts (default 1)")
    b.add_argument("--cold", action="store_true", help="Taichi offline cache off: first step = full compile")
    b.add_argument("--energy-bookkeeping", action="store_true",
                   help="record the dissipated energy as runs do (default off, as LAMMPS: no force changes)")
    b.add_argument("--lammps", action=argparse.BooleanOptionalAction, default=None,
                   help="run the LAMMPS reference on the sphere pack (default: when `lmp` is installed)")
    b.add_argument("--flume", metavar="SCENE", default=None,
                   help="instead of the packs: run this fed flume scene (e.g. crrel_smooth_q053) cold and with "
                        "its kernels cached, on the largest of --threads; simulated s per wall s and the "
                        "wall time by stage")
    b.add_argument("--flume-span", type=float, default=None, metavar="SECONDS",
                   help="with --flume: cap each phase at this many simulated seconds (default: the whole run)")
    b.set_defaults(func=_bench)
    st = sub.add_parser("stability", help="largest stable dt per scene kind against 2 sqrt(m/k_n); guard messages")
    st.add_argument("--scenes", nargs="+", default=None, help="scene kinds (default: all)")
    st.add_argument("--time", type=float, default=None, help="simulated time per trial [s] (default per scene)")
    st.add_argument("--out", default=None, help="write this JSON (e.g. docs/results/stability.json)")
    st.add_argument("--threads", type=int, default=1, help="CPU threads for Taichi (default 1)")
    st.set_defaults(func=_stability)
    ls = sub.add_parser("layer-strength", help="the load per width at which a single layer of floes rafts "
                                               "(a strip pushed onto a barrier by Eq. 4)")
    ls.add_argument("--vw", type=float, nargs="+", required=True, help="water speeds [m/s] (load tau Lc per width)")
    ls.add_argument("--cd", type=float, help="drag coefficient (default 0.035: rough 0.053, Phase 1)")
    ls.add_argument("--width", type=float, help="strip width [m] (default 1)")
    ls.add_argument("--length", type=float, help="layer length Lc [m] (default 4)")
    ls.add_argument("--edge-rule", choices=["both", "either"], help="where mu_e applies (default: the scene files')")
    ls.add_argument("--ice-edge", type=float, help="ice edge friction mu_e (default: Table 3)")
    ls.add_argument("--ice-flat", type=float, help="ice flat-surface friction mu_s (default: Table 3)")
    ls.add_argument("--kt-ratio", type=float, help="tangential stiffness k_t / k_n (default: Table 3)")
    ls.add_argument("--drag-point", choices=["centre", "underside"],
                    help="where a floe's Eq. 4 share acts (default: the scene files', underside)")
    ls.add_argument("--tilt", type=float, help="random initial tilt, standard deviation [rad] (default 0)")
    ls.add_argument("--heave", type=float, help="random initial height offset, standard deviation [m] (default 0)")
    ls.add_argument("--seconds", type=float, help="simulated time [s] (default 30)")
    ls.add_argument("--dt", type=float, help="time step [s] (default: Table 3)")
    ls.add_argument("--ice", action="append", default=[], metavar="KEY=VALUE",
                    help="an [ice] key of the scene file for the strip's floes (TOML value, repeatable), "
                         "e.g. distribution='\"crrel_model_ice\"' (default: the paper's floes)")
    ls.add_argument("--seeds", type=int, nargs="+", default=[1], help="seeds (default 1)")
    ls.add_argument("--out", default=None, help="write the results as JSON")
    _backend_args(ls, "CPU threads for Taichi (default 1)")
    ls.set_defaults(func=_layer_strength)
    fs = sub.add_parser("scale", help="write the Froude-similar scene file at length ratio lambda "
                                      "(lengths x lambda, speeds and times x lambda^1/2)")
    fs.add_argument("scene", help="scene file or built-in scene name")
    fs.add_argument("--factor", type=float, required=True, help="length ratio lambda > 0 (e.g. 25)")
    fs.add_argument("--out", required=True, help="the scaled scene file to write (.toml)")
    fs.add_argument("--name", default=None, help="the scaled case's name (default NAME_xLAMBDA)")
    fs.set_defaults(func=_scale)
    for sp in sub.choices.values():
        _log_args(sp)
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        setup_logging(args.verbose, args.quiet, args.log_level)
        return args.func(args)
    except InstabilityError as e:
        print(f"ticeboom: the run became unstable and was stopped: {e}\n"
              "ticeboom: the outputs up to the last good row and the last checkpoint are kept", file=sys.stderr)
        return 3
    except ContactOverflowError as e:
        print(f"ticeboom: error: {e}\n"
              "ticeboom: the outputs up to the last good row and the last checkpoint are kept; the run resumes "
              "from its checkpoint with --resume --set numerics.max_neighbours=N",
              file=sys.stderr)
        return 2
    except TiceboomError as e:
        print(f"ticeboom: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("ticeboom: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
