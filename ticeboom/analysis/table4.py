"""`ticeboom table4`: run the paper's flume cases (seeds as replicates) and
write table4.csv and table4.md beside the paper's rows, into --out (default:
the first --runs folder, runs/table4).

Each run goes to RUNS/<case>/seed<k>/ (run.h5, summary.json, forces.png);
the (case, seed) runs go through the sweep machinery (ticeboom/tools/sweep.py):
Dask worker processes run the replicates in parallel where the cores allow
(or the cluster behind --scheduler), a crashed run or dead worker is retried,
and a run whose summary.json is complete is not repeated, so the command can
be resumed; --collect-only only rebuilds the table.
"""
from __future__ import annotations

import csv
import json
import sys
from pathlib import Path

import numpy as np

from ..errors import OutputError, TiceboomError
from ..io.output import open_run
from .outcomes import outcome_lines
from .paper_data import table4_row
from ..flume.scenefile import load_case, scenes_dir
from ..tools.cluster import summary_complete

COLUMNS = ["discharge", "walls", "source", "Cd1", "Cd2", "Vw1", "Vw2", "F_boom", "F_wall", "H1", "H2", "length",
           "replicates", "boom_held", "dt", "wall_time_s", "sim_time_s", "force_balance_error",
           "energy_balance_error", "floes", "start", "changed", "stop_reason",
           "F_boom_sd", "F_wall_sd", "H1_sd", "H2_sd", "length_sd", "phase1_floes", "phase1_length"]
UNITS = dict(discharge="m^3/s", Vw1="m/s", Vw2="m/s", F_boom="N", F_wall="N", H1="m", H2="m", length="m", dt="s",
             wall_time_s="s", sim_time_s="s", F_boom_sd="N", F_wall_sd="N", H1_sd="m", H2_sd="m", length_sd="m",
             phase1_length="m")
SPREAD = ("F_boom", "F_wall", "H1", "H2", "length")


PHYSICS_TABLES = ("channel", "water", "ice", "friction", "boom", "contact")


def run_record(run_dir: Path) -> dict | None:
    """The case a run was made with, {"case": case as a dict, "scene_toml":
    the scene file's text when it started}: from its run.h5, else from the
    case.json kept beside its summary (write_run_record); None if neither."""
    run_dir = Path(run_dir)
    if (run_dir / "run.h5").is_file():
        with open_run(run_dir / "run.h5") as f:
            return {"case": json.loads(f.attrs["case_json"]), "scene_toml": str(f.attrs.get("scene_toml", ""))}
    try:
        return json.loads((run_dir / "case.json").read_text())
    except (OSError, ValueError):
        return None


def write_run_record(run_dir: Path, dest: Path):
    """Keep a run's case (run_record) as dest/case.json, so that its small
    results (summary.json, jam_theory.json) are labelled without run.h5."""
    rec = run_record(run_dir)
    if rec is None:
        raise OutputError(f"{run_dir}: no run.h5 or case.json to take the run's case from")
    Path(dest).mkdir(parents=True, exist_ok=True)
    (Path(dest) / "case.json").write_text(json.dumps(rec, indent=1))


def physics_changes(run_dir: Path, scene: Path | None = None) -> str:
    """The physical parameters in which a run differs from a scene file, e.g.
    "boom.density=900"; "" when none. The scene file is `scene` where it is
    given and exists (the case's file as it is now: a table made after the
    scene files changed labels old runs by what differs from the current
    files), else the text the run stored when it started (what it set with
    --set). Seeds, numerics, the feed start and outputs are not physics and
    are not listed. A run kept without its run.h5 is read from its
    case.json (run_record); with neither, "" ."""
    import tomllib

    from ..flume.scenefile import case_from_dict, case_to_dict
    rec = run_record(run_dir)
    if rec is None:
        return ""
    case, text = rec["case"], rec["scene_toml"]
    if scene is not None and Path(scene).is_file():
        text = Path(scene).read_text()
    base = case_to_dict(case_from_dict(tomllib.loads(text)))
    try:            # a key the run's code did not have yet takes its default, which keeps the behaviour it had
        case = case_to_dict(case_from_dict(case))
    except TiceboomError:
        pass
    out = []
    for t in PHYSICS_TABLES:
        for k, v in case.get(t, {}).items():
            if base[t].get(k) != v:
                out.append(f"{t}.{k}={v:g}" if isinstance(v, float) else f"{t}.{k}={v}")
    return " ".join(out)


def discharge_of(name: str) -> float:
    """crrel_rough_q043 -> 0.043."""
    return int(name.rsplit("_q", 1)[1]) / 1000.0


def our_row(case, summaries: list[dict]) -> dict:
    """Mean over replicates (runs where the boom held, if any held; all otherwise)."""
    held = [s for s in summaries if s["boom_held"]]
    use = held or summaries
    m = lambda k: float(np.mean([s[k] for s in use]))  # noqa: E731
    sd = lambda k: float(np.std([s[k] for s in use], ddof=1)) if len(use) > 1 else float("nan")  # noqa: E731
    return dict(discharge=discharge_of(case.name), walls=case.channel.walls, source="ticeboom",
                Cd1=case.water.cd1, Cd2=case.water.cd2, Vw1=case.water.vw1, Vw2=case.water.vw2,
                F_boom=m("boom_force_N"), F_wall=m("wall_force_N"), H1=m("H1_m"), H2=m("H2_m"),
                length=m("length_m"), replicates=len(use), boom_held=f"{len(held)}/{len(summaries)}",
                dt=summaries[0]["dt_s"], wall_time_s=m("wall_time_s"), sim_time_s=m("sim_time_s"),
                force_balance_error=m("force_balance_error"), energy_balance_error=m("energy_balance_error"),
                floes=m("floe_count"), start=case.feed.start,
                stop_reason="; ".join(sorted({s["stop_reason"] for s in summaries})),
                **{f"{k}_sd": sd(key) for k, key in zip(SPREAD, ("boom_force_N", "wall_force_N", "H1_m", "H2_m",
                                                               "length_m"))},
                phase1_floes=float(np.mean([s["floes_fed"] for s in summaries])),
                phase1_length=float(np.mean([s["phase1_length_m"] for s in summaries])),
                runs=[dict(s) for s in summaries])


def collect(scenes: Path, cases: list[str], seeds: list[int], runs: list[Path], overrides: dict) -> list[dict]:
    """Paper rows and one ticeboom row per case and runs folder (e.g. a
    prefill set and a feed set), or a "not run" row."""
    rows = []
    for name in cases:
        case = load_case(scenes / f"{name}.toml", overrides)
        q = discharge_of(name)
        for src in ("experiment", "paper_simulation"):
            r = table4_row(q, case.channel.walls, src)
            if r is not None:
                rows.append(dict(r))
        found = False
        for root in runs:
            summ = [s for seed in seeds if (s := summary_complete(root / name / f"seed{seed}")) is not None]
            if summ:
                row = our_row(case, summ)
                row["start"] = _start_of(root / name, case.feed.start)
                row["changed"] = " ".join(sorted({physics_changes(root / name / f"seed{seed}",
                                                                  scenes / f"{name}.toml") for seed in seeds
                                                  } - {""}))
                rows.append(row)
                found = True
        if not found:
            rows.append(dict(discharge=q, walls=case.channel.walls, source="ticeboom", Cd1=case.water.cd1,
                             Cd2=case.water.cd2, Vw1=case.water.vw1, Vw2=case.water.vw2, replicates=0,
                             boom_held="not run", stop_reason="not run"))
    return rows


def _start_of(case_dir: Path, default: str) -> str:
    """The feed start the runs of a case used (from their run.h5 parameters):
    one word when all agree, else each seed's ("seed1 prefill, seed2 feed")."""
    starts = {}
    for d in sorted(case_dir.glob("seed*")):
        if (rec := run_record(d)) is not None:
            starts[d.name] = rec["case"]["feed"]["start"]
    if not starts:
        return default
    if len(set(starts.values())) == 1:
        return next(iter(starts.values()))
    return ", ".join(f"{k} {v}" for k, v in starts.items())


def write_table(rows: list[dict], out: Path, command: str):
    out.mkdir(parents=True, exist_ok=True)
    with open(out / "table4.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=COLUMNS, extrasaction="ignore")
        w.writeheader()
        for r in rows:
            w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in r.items()})
    lines = ["# Table 4: experiments, the paper's simulations and ticeboom", "",
             f"Produced by `{command}` (units: N, mm, m; relative differences against the "
             "paper's simulated row).", "",
             "| Q (m^3/s) | walls | source | Cd1 | Cd2 | Vw1 | Vw2 | F_boom | F_wall | H1 (mm) | H2 (mm) | length (m) | "
             "held | runs | start | changed | dt (s) | wall time (min) |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    failed_any = False
    for r in rows:
        ref = table4_row(r["discharge"], r["walls"], "paper_simulation") if r["source"] == "ticeboom" else None
        failed = str(r.get("boom_held", "")).startswith("0/")      # no replicate held: no equilibrium
        failed_any |= failed

        def cell(k, scale=1.0, fmt="{:.1f}", r=r, ref=ref, failed=failed):
            v = r.get(k)
            if v is None or (isinstance(v, float) and not np.isfinite(v)):
                return "—"
            s = fmt.format(v * scale)
            spread = r.get(f"{k}_sd")
            if spread is not None and np.isfinite(spread):
                s += " ± " + fmt.format(spread * scale)
            if failed and k != "H1":
                return f"[{s}]"
            if ref is not None and ref.get(k):
                s += f" ({100 * (v - ref[k]) / ref[k]:+.0f} %)"
            return s
        lines.append("| " + " | ".join([
            f"{r['discharge']:.3f}", r["walls"], r["source"], f"{r['Cd1']:.3f}", f"{r['Cd2']:.3f}",
            f"{r['Vw1']:.3f}", f"{r['Vw2']:.3f}", cell("F_boom"), cell("F_wall"), cell("H1", 1e3, "{:.0f}"),
            cell("H2", 1e3, "{:.0f}"), cell("length"), str(r.get("boom_held", "")),
            str(r.get("replicates", "")), str(r.get("start", "")), str(r.get("changed", "")), str(r.get("dt", "")),
            f"{r['wall_time_s'] / 60:.0f}" if "wall_time_s" in r else ""]) + " |")
    if failed_any:
        lines += ["", "[ ]: the boom failed in every run of the case (ice passed it): the values are those of "
                  "the last seconds before the run stopped, not an equilibrium, and are not compared."]
    lines += error_lines(rows) + outcome_lines(rows) + run_lines(rows)
    (out / "table4.md").write_text("\n".join(lines) + "\n")


def _held_majority(r: dict) -> bool:
    held, _, total = str(r.get("boom_held", "")).partition("/")
    return held.isdigit() and total.isdigit() and 2 * int(held) > int(total)


def error_lines(rows: list[dict]) -> list[str]:
    """Mean |relative error| of F_boom and F_wall against the experiments over
    the cases whose boom held in a majority of runs, for ticeboom and for the
    paper's simulations on the same cells: one line per time step for the
    runs with the scene files' physics, and one per time step and change
    for runs that changed it (`changed`, e.g. another floe-size
    distribution), never pooled with them."""
    out = []
    groups = sorted({(r["dt"], r.get("changed") or "") for r in rows if r["source"] == "ticeboom" and "dt" in r},
                    key=lambda g: (g[1] != "", g[1], g[0]))
    for dt, changed in groups:
        ours, paper, cases = [], [], []
        for r in rows:
            if (r["source"] != "ticeboom" or r.get("dt") != dt or (r.get("changed") or "") != changed
                    or not _held_majority(r)):
                continue
            exp = table4_row(r["discharge"], r["walls"], "experiment")
            sim = table4_row(r["discharge"], r["walls"], "paper_simulation")
            if exp is None or sim is None:
                continue
            cases.append(f"{r['walls']} {r['discharge']:.3f}")
            for k in ("F_boom", "F_wall"):
                ours.append(abs(r[k] - exp[k]) / exp[k])
                paper.append(abs(sim[k] - exp[k]) / exp[k])
        what = f"dt = {dt:g} s" + (f", with {changed}" if changed else "")
        if cases:
            out += ["", f"Mean |error| of F_boom and F_wall against the experiments, {what}, over the "
                    f"cases held in a majority of runs ({', '.join(cases)}): ticeboom {100 * np.mean(ours):.0f} %, "
                    f"the paper's simulations {100 * np.mean(paper):.0f} % on the same cells."]
        else:
            out += ["", f"{what}: no case with an experiment row held in a majority of runs."]
    return out


def run_lines(rows: list[dict]) -> list[str]:
    """One line per run: its outcome, the floes that passed the boom (under,
    over), the Phase 1 cover (floes fed, length) and the final values."""
    out = ["", "## Runs", "",
           "| Q (m^3/s) | walls | dt (s) | seed | outcome | passed (under, over) | Phase 1 floes | "
           "Phase 1 length (m) | H1 (mm) | F_boom (N) | F_wall (N) | H2 (mm) | length (m) | changed |",
           "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        for s in sorted(r.get("runs", []), key=lambda s: s["seed"]):
            out.append("| " + " | ".join([
                f"{r['discharge']:.3f}", r["walls"], f"{s['dt_s']:g}", str(s["seed"]),
                "held" if s["boom_held"] else f"failed ({s['stop_reason']})",
                f"{s['floes_passed']} ({s.get('floes_passed_under', '-')}, {s.get('floes_passed_over', '-')})",
                str(s["floes_fed"]), f"{s['phase1_length_m']:.2f}", f"{1e3 * s['H1_m']:.1f}",
                f"{s['boom_force_N']:.2f}", f"{s['wall_force_N']:.2f}", f"{1e3 * s['H2_m']:.1f}",
                f"{s['length_m']:.2f}", str(r.get("changed", ""))]) + " |")
    return out


def tasks_of(scenes: Path, cases: list[str], seeds: list[int], root: Path, overrides: dict) -> list:
    """The (case, seed) runs as sweep tasks: RUNS/<case>/seed<k>/."""
    from ..tools.cluster import Task
    root = Path(root).resolve()
    return [Task(f"{name}/seed{seed}", str((scenes / f"{name}.toml").resolve()), str(root / name / f"seed{seed}"),
                 {**overrides, "seed": seed}, {"case": name, "seed": seed})
            for name in cases for seed in seeds]


def check_cases_of(tasks):
    """Every (case, seed): scene file and flume geometry, before anything runs."""
    from ..tools.sweep import check_cases
    by_scene = {}
    for t in tasks:
        by_scene.setdefault(t.scene, []).append(t)
    for scene, ts in by_scene.items():
        check_cases(scene, [t.overrides for t in ts], [t.run_id for t in ts])


def main(args) -> int:
    from ..flume.scenefile import parse_overrides
    from ..tools.cluster import check_records, cluster_client, execute, prepare_workers
    scenes = Path(args.scenes) if args.scenes else scenes_dir()
    cases = args.cases or sorted(p.stem for p in scenes.glob("crrel_*.toml"))
    over = parse_overrides(args.set)
    runs = [Path(r) for r in args.runs]
    if not args.collect_only:
        tasks = tasks_of(scenes, cases, args.seeds, runs[0], over)
        check_cases_of(tasks)                                   # validate all before running any
        check_records(tasks)                                    # run folders made for other cases: refused
        todo = [t for t in tasks if summary_complete(t.out) is None]
        if todo:
            # replicates in parallel where the cores allow: Dask workers, one Taichi thread each
            # (--threads T per worker); or the cluster behind --scheduler
            threads = args.threads or 1
            with cluster_client(getattr(args, "scheduler", None), getattr(args, "workers", None), threads,
                                args.arch, len(todo), quiet=args.quiet) as client:
                prepare_workers(client, args.arch, threads)
                outcome = execute(tasks, client, getattr(args, "retries", 2), args.arch, threads,
                                  progress=not args.quiet)
            failed = {k: o.status for k, o in outcome.items() if o.status.startswith("failed")}
            for k, st in failed.items():
                sys.stderr.write(f"table4: {k}: {st}\n")
    rows = collect(scenes, cases, args.seeds, runs, over)
    cmd = "ticeboom table4 " + " ".join(sys.argv[2:]) if len(sys.argv) > 2 else "ticeboom table4"
    out = Path(args.out) if args.out else runs[0]
    write_table(rows, out, cmd)
    print((out / "table4.md").read_text())
    return 0
