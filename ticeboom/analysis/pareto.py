"""Run time against error: the Pareto table of the numerical options.

Input: sweep folders (ticeboom sweep, scenes/sweeps/pareto_*.toml) of one
short flume, each option run with several seeds. A granular flume is chaotic:
two runs that differ in the last bit of one contact end in different jams,
so the error of an option is the difference of its *ensemble mean* from the
reference ensemble (dt = 0.25 ms), given with its standard error; a
difference smaller than about two standard errors is not resolved by that
many seeds.

For each option set (dt, skin, rotation scheme and reuse distance, as each
run was made: read from the case its sweep recorded) and each quantity users read, F_boom, F_wall, F_boom + F_wall, H2
and the cover length, the table gives the mean, the difference from the
reference in per cent and its standard error; plus the mean energy balance
error and the run time (mean wall time and its ratio to the reference; the
runs of one sweep share the machine the same way, so compare ratios).
An option is on the Pareto front when no other is both faster and has a
smaller largest resolved error.

    python -m ticeboom.analysis.pareto runs/pareto --out docs/results       # pareto.csv, pareto.md, pareto.png
    python -m ticeboom.analysis.pareto time runs/pareto --sweep scenes/sweeps/pareto_dt.toml --out runs/pareto_time
    python -m ticeboom.analysis.pareto runs/pareto --times runs/pareto_time --out docs/results

Run times: the runs of the sweeps share the machine with whatever else runs
(a sweep that ran beside other jobs looks slower), so `time` reruns every
option set once (seed 1, the sweep's base scene and [set], one thread), in
rounds that go through all options in turn, and keeps each option's
fastest run; `--times` puts those into the table.
"""
from __future__ import annotations

import argparse
import csv
import math
import sys
from pathlib import Path

import numpy as np

from ..errors import SceneError

QUANTITIES = [("boom_force_N", "F_boom"), ("wall_force_N", "F_wall"), ("total_force_N", "F_boom+F_wall"),
              ("H2_m", "H2"), ("length_m", "length")]
OPTIONS = ("dt", "skin", "rotation", "reuse_distance")      # the numerics an option set is made of
REFERENCE_DT = 2.5e-4                                           # s: the reference runs (pareto_dt.toml)


def _value(text: str):
    try:
        return float(text)
    except ValueError:
        return text


def _options(run_dir: Path) -> tuple:
    """The numerical options a run was made with, from the case its sweep
    recorded (sweep_case.json). A key added after the run was made takes the
    behaviour runs had before it existed (checkpoint.LEGACY), else its default."""
    import json
    from ..flume.checkpoint import with_defaults
    path = run_dir / "sweep_case.json"
    try:
        num = with_defaults(json.loads(path.read_text())["case"])["numerics"]
    except (OSError, ValueError, KeyError):
        raise SceneError("sweep run", str(run_dir), "a run folder of `ticeboom sweep` with sweep_case.json") from None
    return tuple(sorted((f"numerics.{k}", num[k]) for k in OPTIONS))


def read_runs(folders) -> list[dict]:
    """Finished runs of the sweep folders, each with its full option set."""
    runs = []
    for folder in folders:
        path = Path(folder) / "sweep.csv"
        if not path.is_file():
            raise SceneError("sweep folder", str(folder), "a folder with sweep.csv (ticeboom sweep --out)")
        with open(path) as f:
            for row in csv.DictReader(f):
                if not (row["status"] == "done" or row["status"].startswith("retried")):
                    continue
                r = {k: _value(v) for k, v in row.items()}
                r["total_force_N"] = r["boom_force_N"] + r["wall_force_N"]
                r["options"] = _options(Path(folder) / row["run_id"])
                runs.append(r)
    return runs


def reference(runs: list[dict]) -> tuple:
    """The option set of the reference runs: the one at dt = REFERENCE_DT."""
    refs = sorted({r["options"] for r in runs if dict(r["options"])["numerics.dt"] == REFERENCE_DT})
    if len(refs) != 1:
        raise SceneError("runs", f"{len(refs)} option sets at dt = 0.25 ms",
                         "exactly one: the reference runs (pareto_dt.toml)")
    return refs[0]


def _label(options: tuple, ref: tuple) -> str:
    """dt, then the options that differ from the reference's."""
    d, base = dict(options), dict(ref)
    parts = [f"dt {d['numerics.dt'] * 1e3:g} ms"]
    if d["numerics.skin"] != base["numerics.skin"]:
        parts.append(f"skin {d['numerics.skin'] * 1e3:g} mm")
    if d["numerics.rotation"] != base["numerics.rotation"]:
        parts.append(str(d["numerics.rotation"]))
    if d["numerics.reuse_distance"] != base["numerics.reuse_distance"]:
        parts.append(f"reuse {d['numerics.reuse_distance'] * 1e6:g} um")
    return ", ".join(parts)


def time_options(runs: list[dict], sweep_file, out, rounds: int = 2) -> dict:
    """Wall time [s] of one run (seed 1) per option set of `runs`, the
    fastest of `rounds` rounds; each run in its own `ticeboom run` process."""
    import json
    import subprocess
    from ..tools.sweep import load_sweep
    sw = load_sweep(sweep_file)
    base = {k: v for k, v in sw.fixed.items() if k != "numerics.check_dt"}
    options = sorted({r["options"] for r in runs})
    ref = reference(runs)
    times: dict[str, float] = {}
    for rnd in range(rounds):
        for opts in options:
            label = _label(opts, ref)
            folder = Path(out) / f"round{rnd}" / label.replace(", ", "_").replace(" ", "")
            sets = {**base, **dict(opts), "seed": 1, "numerics.check_dt": False}
            cmd = ["ticeboom", "run", str(sw.scene), "--out", str(folder), "--threads", "1", "--quiet",
                   "--no-render", "--overwrite"]
            for k, v in sets.items():
                cmd += ["--set", f"{k}={json.dumps(v)}"]
            subprocess.run(cmd, check=True, capture_output=True)
            wall = json.loads((folder / "summary.json").read_text())["wall_time_s"]
            times[label] = min(times.get(label, float("inf")), wall)
            print(f"round {rnd + 1}/{rounds}  {label}: {wall:.1f} s", file=sys.stderr, flush=True)
    (Path(out) / "times.json").write_text(json.dumps(times, indent=1))
    return times


def table(runs: list[dict], times: dict | None = None) -> list[dict]:
    """One row per option set: ensemble means, differences from the
    reference with standard errors, run time; Pareto flag."""
    groups: dict[tuple, list[dict]] = {}
    for r in runs:
        groups.setdefault(r["options"], []).append(r)
    ref_key = reference(runs)
    stats = {}
    for key, rs in groups.items():
        s = {}
        for q, _ in QUANTITIES:
            v = np.array([r[q] for r in rs], float)
            s[q] = (v.mean(), v.std(ddof=1) / math.sqrt(len(v)) if len(v) > 1 else float("nan"))
        s["wall"] = times[_label(key, ref_key)] if times else float(np.mean([r["wall_time_s"] for r in rs]))
        s["energy"] = float(np.mean([r["energy_balance_error"] for r in rs]))
        s["held"] = sum(bool(r["boom_held"]) for r in rs)
        s["n"] = len(rs)
        stats[key] = s
    ref = stats[ref_key]
    rows = []
    for key, s in sorted(stats.items(), key=lambda kv: -kv[1]["wall"]):
        row = dict(options=_label(key, ref_key), seeds=s["n"], boom_held=f"{s['held']}/{s['n']}",
                   wall_time_s=s["wall"], time_ratio=s["wall"] / ref["wall"], energy_balance_error=s["energy"])
        worst = 0.0
        for q, name in QUANTITIES:
            m, se = s[q]
            m0, se0 = ref[q]
            diff = 100.0 * (m - m0) / m0
            err = 100.0 * math.sqrt(se ** 2 + se0 ** 2) / abs(m0) if key != ref_key else 100.0 * se0 / abs(m0)
            row[f"{name}_mean"] = m
            row[f"{name}_diff_pct"] = diff if key != ref_key else 0.0
            row[f"{name}_se_pct"] = err
            if key != ref_key and abs(diff) > 2 * err:
                worst = max(worst, abs(diff))
        row["largest_resolved_diff_pct"] = worst
        rows.append(row)
    for row in rows:
        row["pareto"] = not any(o["time_ratio"] < row["time_ratio"] and
                                o["largest_resolved_diff_pct"] <= row["largest_resolved_diff_pct"]
                                for o in rows if o is not row)
    return rows


def write(rows: list[dict], out: Path, command: str,
          time_note: str = "mean wall time of one run of the sweeps on one thread."):
    out.mkdir(parents=True, exist_ok=True)
    cols = list(rows[0])
    with open(out / "pareto.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=cols)
        w.writeheader()
        for r in rows:
            w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in r.items()})
    head = ["options", "seeds", "held", "run time (s)", "time / ref"] + \
        [f"{n} (diff ± se, %)" for _, n in QUANTITIES] + ["energy error", "Pareto"]
    lines = ["# Run time against error", "",
             f"Produced by `{command}`. Means over the seeds; differences from the dt = 0.25 ms reference "
             "ensemble, ± the standard error of the difference (a difference within about two of them is "
             "not resolved by this many seeds). Run time: " + time_note, "",
             "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        cells = [r["options"], str(r["seeds"]), r["boom_held"], f"{r['wall_time_s']:.0f}", f"{r['time_ratio']:.2f}"]
        for _, n in QUANTITIES:
            cells.append(f"{r[n + '_mean']:.4g} ({r[n + '_diff_pct']:+.1f} ± {r[n + '_se_pct']:.1f})")
        cells += [f"{r['energy_balance_error']:.1e}", "yes" if r["pareto"] else ""]
        lines.append("| " + " | ".join(cells) + " |")
    (out / "pareto.md").write_text("\n".join(lines) + "\n")
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(8, 5.5))
    for r in rows:
        for (_, n), mk in zip(QUANTITIES[:3], "ovs"):
            ax.errorbar(r["time_ratio"], abs(r[n + "_diff_pct"]), yerr=r[n + "_se_pct"], fmt=mk, ms=5,
                        color="C0" if r["pareto"] else "0.6", alpha=0.8)
        ax.annotate(r["options"], (r["time_ratio"], abs(r["F_boom_diff_pct"])), fontsize=6, rotation=60,
                    xytext=(2, 4), textcoords="offset points")
    ax.set_xscale("log")
    ax.set_xlabel("run time / reference (dt = 0.25 ms)")
    ax.set_ylabel("|difference of the ensemble mean| (%)\nF_boom (o), F_wall (v), total (s)")
    ax.set_title("Short rough flume: run time against error (blue: Pareto front)")
    fig.tight_layout()
    fig.savefig(out / "pareto.png", dpi=130)
    plt.close(fig)


def _folders(paths) -> list[Path]:
    folders = []
    for f in map(Path, paths):
        folders += [f] if (f / "sweep.csv").is_file() else sorted(d for d in f.iterdir() if (d / "sweep.csv").is_file())
    return folders


def main(argv=None) -> int:
    import json
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["time"]:
        p = argparse.ArgumentParser(prog="python -m ticeboom.analysis.pareto time")
        p.add_argument("runs", nargs="+")
        p.add_argument("--sweep", required=True, help="a sweep file of the runs: its base scene and [set]")
        p.add_argument("--out", required=True)
        p.add_argument("--rounds", type=int, default=2)
        a = p.parse_args(argv[1:])
        print(json.dumps(time_options(read_runs(_folders(a.runs)), a.sweep, a.out, a.rounds), indent=1))
        return 0
    p = argparse.ArgumentParser(prog="python -m ticeboom.analysis.pareto", description=__doc__.split("\n\n")[0])
    p.add_argument("runs", help="a folder holding the sweep folders (runs/pareto), or sweep folders",
                   nargs="+")
    p.add_argument("--times", default=None, help="a `time` folder (times.json): run times from there")
    p.add_argument("--out", default="docs/results")
    a = p.parse_args(argv)
    times = json.loads((Path(a.times) / "times.json").read_text()) if a.times else None
    rows = table(read_runs(_folders(a.runs)), times)
    cmd = ("python -m ticeboom.analysis.pareto " + " ".join(a.runs) + (f" --times {a.times}" if a.times else "")
           + f" --out {a.out}")
    note = ("the fastest of two runs (seed 1, one thread) per option, the options in turn "
            "(`python -m ticeboom.analysis.pareto time`)." if times
            else "mean wall time of one run of the sweeps on one thread.")
    write(rows, Path(a.out), cmd, note)
    print((Path(a.out) / "pareto.md").read_text())
    return 0


if __name__ == "__main__":
    sys.exit(main())
