"""The covers of flume runs as the experiments measured them at rest: the
floes in the cover, its area fraction and its thickness profile at stations
1.22 m apart (ticeboom.flume.measure.cover_report), at the end of Phase 1
(the cover behind the barrier) and at the end of the run.

A run records them in summary.json (phase1_* and cover_* keys). For a run
that did not, they are measured on its run.h5's "end of phase 1" and "end
of run" snapshots and kept beside it as covers.json, so that the table
(`ticeboom covers`) is rebuilt from the small results alone.
"""
from __future__ import annotations

import csv
import json
import sys
from pathlib import Path

import numpy as np

from ..errors import SceneError
from ..flume.measure import COVER_BIN, PROFILE_SPACING, PROBE_DIAMETER, cover_extent, cover_report
from ..io.output import open_run, read_snapshot

LABELS = {"phase1": "end of phase 1", "cover": "end of run"}


def measure_run_h5(path) -> dict:
    """{"phase1": report, "cover": report} (measure.cover_report) of the
    floes on the run's end-of-Phase-1 and end-of-run snapshots; a report is
    None where the run has no such snapshot."""
    with open_run(path) as f:
        case = json.loads(f.attrs["case_json"])
        R1, R2 = f["scene/R1"][()], f["scene/R2"][()]
        floe = np.zeros(len(R1), bool)
        floe[f["scene/floe_index"][()].astype(int)] = True
        ls = float(case.get("length_scale", 1.0))
        width = float(case["channel"]["width"])
        probe = float(case.get("output", {}).get("probe_diameter", PROBE_DIAMETER * ls))
        names = {str(f["snapshots"][k].attrs["label"]): f"snapshots/{k}" for k in sorted(f["snapshots"])}
        out = {}
        for key, label in LABELS.items():
            if label not in names:
                out[key] = None
                continue
            s = read_snapshot(f, names[label], with_load=False)
            act = s.active & floe
            x = s.x[act]
            ext = cover_extent(x, (R1 + R2)[act], width, bin_m=COVER_BIN * ls)
            out[key] = cover_report(x, s.axis[act], R1[act], R2[act], ext, width, PROFILE_SPACING * ls,
                                    probe_radius=0.5 * probe)
    return out


def covers_of(run_dir: Path) -> dict:
    """The run's covers: from its summary.json where it recorded them (a run
    resumed past Phase 1 from a checkpoint older than these keys has none),
    else from covers.json, else measured on run.h5 (and written to covers.json)."""
    run_dir = Path(run_dir)
    summ = json.loads((run_dir / "summary.json").read_text()) if (run_dir / "summary.json").is_file() else {}
    if summ.get("phase1_floes", 0) > 0:            # measured by the run (0: resumed from an older checkpoint)
        keys = ("floes", "area_fraction", "profile_x_m", "profile_H_m")
        return {p: {k: summ[f"{p}_{k}"] for k in keys} for p in LABELS}
    kept = run_dir / "covers.json"
    if kept.is_file():
        return json.loads(kept.read_text())
    if not (run_dir / "run.h5").is_file():
        raise SceneError("run", str(run_dir), "a run folder with run.h5, covers.json or a summary.json holding "
                                              "phase1_floes")
    rep = measure_run_h5(run_dir / "run.h5")
    kept.write_text(json.dumps(rep, indent=1) + "\n")
    return rep


def _spread(v) -> str:
    v = np.asarray([x for x in v if np.isfinite(x)], float)
    if len(v) == 0:
        return ""
    return f"{v.mean():.3g}" if len(v) == 1 else f"{v.mean():.3g} ± {v.std(ddof=1):.2g}"


def _mm(v) -> str:
    return "" if v is None else f"{1e3 * v:.0f}"


def covers_main(args) -> int:
    """`ticeboom covers`: the Phase 1 covers of every finished crrel_* run in
    --runs, one row per case and time step -> phase1.csv/.md in --out."""
    from .paper_data import TABLE4
    roots = [Path(r) for r in args.runs]
    groups: dict = {}
    per_run = []
    for d in [d for root in roots for d in sorted(root.glob("crrel_*/seed*"))]:
        if not (d / "summary.json").is_file():
            continue
        summ = json.loads((d / "summary.json").read_text())
        p1 = covers_of(d)["phase1"]
        if p1 is None:
            continue
        H = np.asarray(p1["profile_H_m"], float)
        H = H[np.isfinite(H)] if np.isfinite(H).any() else np.full(1, np.nan)
        row = dict(case=d.parent.name, set=d.parent.parent.name, seed=summ["seed"], dt=summ["dt_s"],
                   floes=p1["floes"], area_fraction=p1["area_fraction"], H1=summ["H1_m"],
                   stations=len(p1["profile_H_m"]), profile_mean=float(H.mean()), profile_min=float(H.min()),
                   profile_max=float(H.max()))
        per_run.append(row)
        groups.setdefault((row["case"], row["set"], row["dt"]), []).append(row)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    cols = ["case", "set", "seed", "dt", "floes", "area_fraction", "H1", "stations", "profile_mean", "profile_min",
            "profile_max"]
    with open(out / "phase1.csv", "w", newline="") as f:
        wr = csv.writer(f)
        wr.writerow(cols)
        for r in per_run:
            wr.writerow([f"{r[k]:.4g}" if isinstance(r[k], float) else r[k] for k in cols])
    paper = {(r["discharge"], r["walls"]): r for r in TABLE4 if r["source"] == "paper_simulation"}
    exp = {(r["discharge"], r["walls"]): r for r in TABLE4 if r["source"] == "experiment"}
    cmd = "ticeboom covers " + " ".join(sys.argv[2:])
    lines = ["# Phase 1 covers", "", f"Produced by `{cmd.strip()}`. The cover behind the barrier at the end of "
             "Phase 1, at rest, per case, set of runs and time step (mean ± standard deviation over the seeds): "
             "floes in the cover, their planar area over its plan area (above 1 where floes overlap in plan), "
             "H1 from 1,000 random probes, and the experiments' procedure: the mean of five probes across the "
             "width at stations 1.22 m apart from the barrier (mean, smallest and largest station). The paper's "
             "runs held 1,800 to 4,500 floes. Thicknesses in mm.", "",
             "| case | set | dt (s) | seeds | floes | area fraction | H1 | stations: mean | smallest | largest | "
             "H1 paper | H1 experiment |", "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for (case, st, dt), rs in sorted(groups.items()):
        walls, q = case.split("_")[1], int(case.rsplit("_q", 1)[1]) / 1000
        pp, ee = paper.get((q, walls), {}), exp.get((q, walls), {})
        fl = [r["floes"] for r in rs]
        span = f"{min(fl):,}" if min(fl) == max(fl) else f"{min(fl):,}-{max(fl):,}"
        lines.append(f"| {case} | {st} | {dt:g} | {len(rs)} | {span} | "
                     f"{_spread([r['area_fraction'] for r in rs])} | {_spread([1e3 * r['H1'] for r in rs])} | "
                     f"{_spread([1e3 * r['profile_mean'] for r in rs])} | "
                     f"{1e3 * np.nanmin([r['profile_min'] for r in rs]):.1f} | "
                     f"{1e3 * np.nanmax([r['profile_max'] for r in rs]):.1f} | "
                     f"{_mm(pp.get('H1'))} | {_mm(ee.get('H1'))} |")
    (out / "phase1.md").write_text("\n".join(lines) + "\n")
    print((out / "phase1.md").read_text())
    return 0
