"""How much of a run's ice is at rest: the share of floe time spent below
given speeds, by phase, from a run's periodic snapshots.

A floe's speed here is the larger of its centre's speed |v| and the rim
speed of its rotation |w| (R1 + R2) [m/s]. Each periodic snapshot is a
sample of the ice at one time (they are written at a fixed interval), so
the floes below a speed, summed over a phase's snapshots and divided by
the active floes summed over them, is the share of that phase's floe time
spent below it.

This bounds what putting resting floes to sleep could save: a floe can
sleep only while it is slower than the sleep speed, so at most that share
of a phase's floe steps could be skipped. With summary.json beside run.h5,
`bound_s` weighs each phase's engine time (wall_time_by_stage_s) by its
share: the engine time sleeping floes could save at most, if a sleeping
floe cost nothing and a floe's cost did not depend on where it is.
"""
import json
from pathlib import Path

import numpy as np

from ..errors import SceneError
from ..io.output import open_run, run_h5_path

SPEEDS = (2e-4, 5e-4, 1e-3)      # m/s: a tenth, a quarter and half of the flume's rest speed (run.rest_speed)
STAGE_PHASE = {"phase1_feeding": 1, "phase1_coming_to_rest": 1, "phase2_moving": 2, "phase2_at_rest": 2}


def resting_shares(run, speeds=SPEEDS) -> dict:
    """Per phase of run (a run folder or its run.h5): the periodic snapshots
    read, the floe samples (active floes summed over them) and, per speed
    [m/s], the share of the samples below it. Key "all": every phase."""
    speeds = _check_speeds(speeds)
    path = run_h5_path(run)
    counts: dict = {}
    with open_run(path) as f:
        floes = f["scene/floe_index"][()].astype(int)
        radius = f["scene/R1"][()][floes] + f["scene/R2"][()][floes]
        for name in sorted(f["snapshots"]) if "snapshots" in f else []:
            g = f["snapshots"][name]
            if str(g.attrs.get("label", "")) != "periodic":
                continue                       # key snapshots are not at the fixed interval
            active = g["active"][()][floes].astype(bool)
            if not active.any():
                continue
            v = np.linalg.norm(g["v"][()][floes][active], axis=1)
            w = np.linalg.norm(g["w"][()][floes][active], axis=1) * radius[active]
            speed = np.maximum(v, w)
            row = counts.setdefault(int(g.attrs["phase"]), np.zeros(2 + len(speeds)))
            row += [1, active.sum()] + [np.count_nonzero(speed < s) for s in speeds]
    if not counts:
        raise SceneError("run", str(run), "a run.h5 with periodic snapshots holding active floes")
    counts["all"] = sum(counts.values())
    out = {}
    for phase, row in counts.items():
        out[phase] = {"snapshots": int(row[0]), "floe_samples": int(row[1]),
                      "below": {float(s): float(n / row[1]) for s, n in zip(speeds, row[2:])}}
    return out


def sleep_bound(run, shares: dict) -> dict | None:
    """Engine time [s] sleeping floes could save at most, per speed: each
    stage's engine time (summary.json's wall_time_by_stage_s) times its
    phase's share below that speed; None without summary.json."""
    p = Path(run)
    summary = (p if p.is_dir() else p.parent) / "summary.json"
    if not summary.is_file():
        return None
    stages = json.loads(summary.read_text()).get("wall_time_by_stage_s", {})
    engine = sum(float(v.get("engine_s", 0.0)) for v in stages.values())
    saved = {}
    for s in shares["all"]["below"]:
        saved[s] = sum(float(v.get("engine_s", 0.0)) * shares.get(STAGE_PHASE.get(k), {"below": {s: 0.0}})["below"][s]
                       for k, v in stages.items())
    return {"engine_s": engine, "saved_s": saved}


def _check_speeds(speeds):
    try:
        speeds = tuple(float(s) for s in speeds)
    except (TypeError, ValueError):
        raise SceneError("speeds", speeds, "speeds [m/s], numbers > 0") from None
    if not speeds or any(not s > 0.0 for s in speeds):
        raise SceneError("speeds", speeds, "one or more speeds [m/s], each > 0")
    return speeds


def resting_main(args) -> int:
    """`ticeboom resting RUN...`: a table of the shares, one row per run and phase."""
    speeds = _check_speeds(args.speeds)
    head = " | ".join(f"below {s * 1e3:g} mm/s" for s in speeds)
    lines = [f"| run | phase | snapshots | floe samples | {head} | engine time (s) | saved at most (s) |",
             "|---|---|---|---|" + "---|" * len(speeds) + "---|---|"]
    rows = {}
    for run in args.runs:
        shares = resting_shares(run, speeds)
        bound = sleep_bound(run, shares)
        rows[str(run)] = {"shares": {str(k): v for k, v in shares.items()}, "bound": bound}
        for phase, r in shares.items():
            cells = " | ".join(f"{r['below'][s]:.3f}" for s in speeds)
            eng = saved = ""
            if phase == "all" and bound is not None:
                eng = f"{bound['engine_s']:.0f}"
                saved = " / ".join(f"{bound['saved_s'][s]:.0f}" for s in speeds)
            lines.append(f"| {run} | {phase} | {r['snapshots']} | {r['floe_samples']} | {cells} | {eng} | {saved} |")
    print("\n".join(lines))
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(rows, indent=1))
    return 0
