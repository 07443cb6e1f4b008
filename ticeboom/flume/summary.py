"""The summary of a flume run (DIR/summary.json and run.h5's summary_json).

Keys carry their unit in the name: _N forces [N], _m lengths [m], _s times
[s], _m_s speeds [m/s]; counts, ratios and flags are plain. Forces are
x components, means over the series rows of the last `run.average` s of
the run (`forces_averaged_over_s` says how long that was);
force_balance_error is |boom + wall + barrier + bed/inlet - drag| / |drag|.
H1_m and H2_m are the mean cover thicknesses the probes measured at the
end of Phase 1 and at the end of the run; boom_heave_m (mean over the same
rows) and boom_heave_max_m (over Phase 2) the rise of the boom logs above
their floating rest height. floe_sizes is the size distribution of the
floes: its name and each shape class's diameter d_m and thickness h_m
[m], probability, and floes in the pool and fed (floesizes.FloeSizes.report).
phase1_floes, phase1_area_fraction, phase1_profile_x_m and phase1_profile_H_m
describe the cover at the end of Phase 1 as the experiments measured it at
rest (measure.cover_report): the floes with centres in it, their planar area
over its plan area (above 1 where they overlap in plan), and the mean probed
thickness across the width at stations 1.22 m apart from its head;
cover_floes, cover_area_fraction, cover_profile_x_m and cover_profile_H_m
the same at the end of the run.
boom_force_per_width_N_m and wall_force_per_width_N_m are those forces over
the channel width width_m [N/m], the loads a boom designer scales.
wall_time_by_stage_s books the wall time per stage of the run (the first
interval of each invocation, which compiles the kernels; settle; Phase 1
while feeding and while coming to rest; Phase 2 moving and at rest):
engine and driver seconds, simulated seconds and their ratio.
"""
from __future__ import annotations

import numpy as np


def run_summary(case, st, ext, H2: float, probes: dict, cover: dict, floe_count: int, energy, sim, dt: float,
                wall_time_s: float, complete: bool, provenance: dict | None = None,
                floe_sizes: dict | None = None) -> dict:
    """The summary dict of a run at its end.

    case: the Case; st: the run's RunState (its rows, counts, Phase 1 results
    and stop reason); ext: the cover's CoverExtent now; H2 [m] and probes:
    the thickness probes now; cover: the cover now as measure.cover_report
    gives it (st.cover1_report: at the end of Phase 1); floe_count: active floes now; energy: the
    engine's energy record now; sim: the engine (time, steps, rebuilds);
    dt [s]; wall_time_s: wall time of the whole run, all its resumes
    included; complete: a stopping rule was reached; provenance: the
    record of ticeboom.io.provenance (code, machine, command, scene hash, start
    and end), stored under "provenance"; floe_sizes: the shape classes and
    their counts (model.floesizes.FloeSizes.report), stored under "floe_sizes"."""
    c, rows = case, st.rows
    t = np.array([r["time"] for r in rows])
    last = t >= t[-1] - c.run.average + 1e-9
    mean = lambda k: float(np.mean([r.get(k, np.nan) for r, keep in zip(rows, last) if keep]))  # noqa: E731
    boom, wall, drag = mean("boom_force"), mean("wall_force"), mean("drag_force")
    barrier, other = mean("barrier_force"), mean("other_force")
    held = st.phase == 2 and st.passed < c.run.fail_fraction * st.fed
    heave = np.array([r.get("boom_heave", np.nan) for r in rows if r["phase"] == 2])
    heave_max = float(np.nanmax(heave)) if np.isfinite(heave).any() else float("nan")
    return dict(
        scene=c.name, seed=c.seed, walls=c.channel.walls,
        cd1=c.water.cd1, vw1_m_s=c.water.vw1, cd2=c.water.cd2, vw2_m_s=c.water.vw2,
        boom_force_N=boom, wall_force_N=wall, barrier_force_N=barrier, bed_inlet_force_N=other,
        under_ice_drag_N=drag, width_m=c.channel.width,
        boom_force_per_width_N_m=boom / c.channel.width, wall_force_per_width_N_m=wall / c.channel.width,
        force_balance_error=abs(boom + wall + barrier + other - drag) / abs(drag) if drag else float("nan"),
        forces_averaged_over_s=float(t[-1] - t[last][0] + c.output.series_interval),
        H1_m=st.H1, H2_m=H2, H1_probe_hits=st.H1_points, H2_probe_hits=int(np.isfinite(probes["thickness"]).sum()),
        length_m=ext.length_m, cover_edge_x_m=ext.edge_x, cover_head_x_m=ext.head_x,
        phase1_length_m=st.cover1.length_m if st.cover1 else float("nan"),
        **{f"phase1_{k}": v for k, v in (st.cover1_report or _NO_COVER).items()},
        **{f"cover_{k}": v for k, v in cover.items()},
        floe_count=floe_count, floes_fed=st.fed, floes_passed=st.passed, floes_removed=st.removed,
        floes_passed_under=st.passed_under, floes_passed_over=st.passed_over,
        boom_held=bool(held), stop_reason=st.stop_reason, complete=complete, phase1_end_s=st.phase1_end,
        energy_balance_error=energy.balance_error, sim_time_s=sim.time,
        wall_time_s=wall_time_s, steps=sim.step_count, dt_s=dt,
        rebuilds=sim.rebuild_count, boom_heave_m=mean("boom_heave"), boom_heave_max_m=heave_max,
        max_neighbours=c.numerics.max_neighbours, wall_time_by_stage_s=stage_times(st.timing),
        floe_sizes=floe_sizes, provenance=provenance)


_NO_COVER = dict(floes=0, area_fraction=float("nan"), profile_x_m=[], profile_H_m=[])


def stage_times(timing: dict) -> dict:
    """Where the run's wall time went: per stage (run.STAGES) the engine's
    time (advancing the steps), the driver's (feed, measurements, output,
    checkpoints) [s], the simulated time [s] and simulated s per wall s."""
    out = {}
    for k, (engine, driver, simulated) in timing.items():
        wall = engine + driver
        out[k] = dict(engine_s=engine, driver_s=driver, simulated_s=simulated,
                      sim_s_per_s=simulated / wall if wall > 0 else float("nan"))
    return out
