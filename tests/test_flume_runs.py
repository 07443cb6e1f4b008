"""Shortened flume runs end to end (ticeboom.flume.run.run_case): the load's
partition between boom and walls, the balances and the outputs, the jam
theory of a run, frictionless walls, and an interrupted run."""
import json

import h5py
import numpy as np
import pytest

from flume_helpers import short_flume
from ticeboom.flume.run import run_case
from ticeboom.flume.scenefile import case_from_dict


@pytest.fixture(scope="module")
def short_runs(tmp_path_factory):
    out = {}
    for walls in ("rough", "smooth", "frictionless"):
        d = tmp_path_factory.mktemp(walls)
        case = short_flume("smooth" if walls == "frictionless" else walls)
        if walls == "frictionless":
            case["friction"] = {"wall": 0.0}
        out[walls] = (run_case(case_from_dict(case), d, progress=False, render_final=walls == "rough"), d)
    return out


@pytest.mark.slow
@pytest.mark.xdist_group("short_flumes")   # one worker computes the three flumes once
def test_short_flume_partition_balance_and_outputs(short_runs):
    rough, d_rough = short_runs["rough"]
    smooth, _ = short_runs["smooth"]
    for s in (rough, smooth):
        assert s["boom_held"], s
        assert s["stop_reason"] == "at rest", s
        assert s["force_balance_error"] < 0.03, s          # F_boom + F_wall = under-ice drag at rest
        assert abs(s["barrier_force_N"]) < 1e-9
        assert s["energy_balance_error"] < 0.02
        assert 0.01 < s["H2_m"] < 0.06 and s["length_m"] > 1.0
        # a boom that holds floats at its rest height: ice riding under it would lift it
        assert abs(s["boom_heave_m"]) < 0.003 and s["boom_heave_max_m"] < 0.01, s
        # nothing rode over the boom, and few of the ~120 floes went under: how
        # many is chaotic (smooth walls, water speeds x (1 + 1e-9, 2e-9, 3e-9):
        # 1, 0, 4 under, F_boom 1.57, 1.77, 1.54 N)
        assert s["floes_passed_over"] == 0 and s["floes_passed_under"] <= 8, s
    # with smooth walls the boom carries more than the walls (as in Table 4).
    # How one run of this short, single-layer cover splits the load between
    # boom and walls is chaotic: water speeds x (1 + 1e-9 ... 3e-9) gave wall
    # shares of 0.03-0.44 (rough) and 0.02-0.25 (smooth), so a
    # single run cannot rank rough against smooth walls (the full cases do:
    # docs/flume_results.md); the total load is steady (the balance above).
    assert smooth["boom_force_N"] > smooth["wall_force_N"]
    need = {"boom_force_N", "wall_force_N", "H1_m", "H2_m", "length_m", "floe_count", "boom_held",
            "energy_balance_error", "sim_time_s", "wall_time_s", "steps", "dt_s"}
    assert need <= set(json.loads((d_rough / "summary.json").read_text()))
    # the covers as the experiments measured them: every floe of the one-layer
    # Phase 1 cover in it, at a random close packing, and stations 1.22 m apart
    # reading one floe thickness; at the end the jam at the boom, its floes in it
    for s in (rough, smooth):
        assert 0.6 < s["phase1_area_fraction"] < 0.91 and s["phase1_floes"] >= 0.95 * s["floes_fed"], s
        assert len(s["phase1_profile_H_m"]) == len(s["phase1_profile_x_m"]) == int(s["phase1_length_m"] / 1.22)
        assert all(0.012 < h < 0.02 for h in s["phase1_profile_H_m"]), s
        assert 0.5 < s["cover_area_fraction"] and 0.9 * s["floe_count"] <= s["cover_floes"] <= s["floe_count"], s
        assert np.nanmean(s["cover_profile_H_m"]) == pytest.approx(s["H2_m"], rel=0.3)
    # the wall time booked by stage: the stages a held run goes through, the simulated
    # time of its intervals, and no more wall time than the run took
    from ticeboom.flume.run import STAGES
    by = rough["wall_time_by_stage_s"]
    assert {"first_interval", "settle", "phase2_moving", "phase2_at_rest"} <= set(by) <= set(STAGES), by
    assert sum(v["simulated_s"] for v in by.values()) == pytest.approx(rough["sim_time_s"], abs=1e-6)
    assert 0 < sum(v["engine_s"] + v["driver_s"] for v in by.values()) <= rough["wall_time_s"]
    assert all(v["sim_s_per_s"] > 0 for v in by.values())
    assert (d_rough / "forces.png").stat().st_size > 10_000
    from ticeboom.io.render_meshes import offscreen_unavailable
    if offscreen_unavailable() is None:                                   # a machine that can draw
        assert len(list((d_rough / "frames").glob("frame_*.png"))) == 1  # the final Fig. 3 frame
    with h5py.File(d_rough / "run.h5") as f:
        assert f["series/time"].shape[0] == f["series/boom_force"].shape[0] > 10
        assert f["series/boom_force"].attrs["units"] == "N"
        assert f["series/boom_heave"].attrs["units"] == "m" and np.isfinite(f["series/boom_heave"][()]).all()
        labels = [f["snapshots"][k].attrs["label"] for k in f["snapshots"]]
        assert "end of phase 1" in labels and labels[-1] == "end of run"
        last = f["snapshots"][sorted(f["snapshots"])[-1]]
        assert {"x", "q", "v", "active", "contacts", "probes"} <= set(last)
        assert "short_rough" in f.attrs["case_json"]


@pytest.mark.slow
@pytest.mark.xdist_group("short_flumes")   # one worker computes the three flumes once
def test_jam_theory_of_the_short_rough_flume(short_runs, tmp_path):
    from ticeboom.analysis.jamtheory import analyze_run
    s, d = short_runs["rough"]
    j = analyze_run(d, tmp_path)
    # mu is the wall friction the drag profile implies: positive where the
    # walls carry load, zero within its noise where the cover came to rest
    # clear of them (one in twelve runs of this flume with water speeds
    # x (1 + k 1e-9): the walls took -0.004 N of 1.80 N and the
    # fit gave mu = -0.13; the other eleven 0.2-0.97 N and mu 0.08-0.48)
    assert 0 < j.K1 < 2 and -0.5 < j.mu < 2
    if s["wall_force_N"] > 0.1 * (s["boom_force_N"] + s["wall_force_N"]):
        assert j.mu > 0
    assert j.mu1 == pytest.approx(j.K1 * j.mu, rel=1e-12)
    # the length beyond which the load grows less than 10 %: none without wall friction
    assert j.x_max_star == (pytest.approx(np.log(10) / (2 * j.mu1)) if j.mu1 > 0 else float("inf"))
    # at rest the integrated drag minus wall shear at the head is the boom's load
    end = j.fig8_f_star[-1] * j.tau_Pa * j.width_m ** 2
    assert end == pytest.approx(s["boom_force_N"], rel=0.15)
    assert len(j.fig9_H_m) >= 3 and all(0 < h < 0.06 for h in j.fig9_H_m)
    # at rest, the force through a cross-section is the drag minus the wall
    # shear upstream of it (Fig. 8's integral), to a few per cent of the
    # total load (the boom's share of it is chaotic: over eleven runs with
    # water speeds x (1 + k 1e-9) the two differed by 0.001-0.128 N, at
    # F_boom 0.80-1.38 N and a steady total of 1.78-1.82 N)
    from ticeboom.analysis.jamtheory import equilibrium_snapshot, section_force
    snap = equilibrium_snapshot(d)
    for k in (len(j.fig8_x_star) // 2, 3 * len(j.fig8_x_star) // 4):
        xs = j.edge_x_m + j.fig8_x_star[k] * j.width_m
        through = section_force(snap["x"], snap["pair_i"], snap["pair_j"], snap["pair_force"], xs)
        integral = j.fig8_f_star[k] * j.tau_Pa * j.width_m ** 2
        assert through == pytest.approx(integral, abs=0.1 * (s["boom_force_N"] + s["wall_force_N"]))
    assert (tmp_path / "fig8.png").stat().st_size > 10_000 and (tmp_path / "jam_theory.json").is_file()
    # a run kept as its small results (summary.json, jam_theory.json; no run.h5) is tabulated from them
    import argparse
    import shutil

    from ticeboom.analysis.jamtheory import table5_main
    from ticeboom.analysis.table4 import physics_changes, write_run_record
    kept = tmp_path / "kept" / "crrel_rough_q043" / "seed1"
    write_run_record(d, kept)
    assert physics_changes(kept) == physics_changes(d) != ""          # the short flume differs from the defaults
    shutil.copy(d / "summary.json", kept / "summary.json")
    shutil.copy(tmp_path / "jam_theory.json", kept / "jam_theory.json")
    assert json.loads((kept / "summary.json").read_text())["boom_held"]
    assert table5_main(argparse.Namespace(runs=[str(tmp_path / "kept")], out=str(tmp_path / "t5"))) == 0
    assert f"| {j.K1:.3f} | {j.mu:.3f} |" in (tmp_path / "t5" / "table5.md").read_text()


def test_an_interrupted_run_still_writes_its_outputs(tmp_path, monkeypatch):
    from ticeboom.flume import run as run_mod
    d = short_flume("smooth")
    d["channel"].update(length=3.0, boom_x=2.5, barrier_upstream=0.5, cover_upstream=1.8)
    calls = {"n": 0}
    real = run_mod.FlumeRun.run

    def interrupting(self):
        adv = self.sim.advance

        def advance(steps, loads=True):
            calls["n"] += 1
            if calls["n"] == 15:
                raise KeyboardInterrupt
            return adv(steps, loads)
        self.sim.advance = advance
        return real(self)
    monkeypatch.setattr(run_mod.FlumeRun, "run", interrupting)
    s = run_case(case_from_dict(d), tmp_path, progress=False, render_final=False)
    assert s["stop_reason"].startswith("interrupted at t = 1.4 s")
    assert json.loads((tmp_path / "summary.json").read_text())["steps"] == 1400
    with h5py.File(tmp_path / "run.h5") as f:
        assert f["series/time"].shape[0] == 14 and "summary_json" in f.attrs


@pytest.mark.slow
@pytest.mark.xdist_group("short_flumes")   # one worker computes the three flumes once
def test_frictionless_walls_boom_carries_all_the_drag_and_f_star_is_x_star(short_runs, tmp_path):
    """With frictionless plane walls nothing but the boom can hold
    the cover, so the force through it grows linearly, f* = x*."""
    from ticeboom.analysis.jamtheory import analyze_run, equilibrium_snapshot, section_force
    s, d = short_runs["frictionless"]
    assert s["boom_held"] and s["stop_reason"] == "at rest", s
    assert abs(s["wall_force_N"]) < 1e-6 * s["boom_force_N"]
    assert s["boom_force_N"] == pytest.approx(s["under_ice_drag_N"], rel=0.03)
    j = analyze_run(d, tmp_path)
    assert abs(j.mu1) < 1e-6 and abs(j.mu) < 1e-6
    x, f = np.array(j.fig8_x_star), np.array(j.fig8_f_star)
    inner = (x > 0.5) & (x < (j.head_x_m - j.edge_x_m) / j.width_m - 0.5)   # away from the loose edge and the head
    slope = np.polyfit(x[inner], f[inner], 1)[0]
    assert slope == pytest.approx(1.0, abs=0.2)                                # f* = x*: the drag is tau per unit area
    # The force through a section balances the drag upstream of it. The
    # snapshot is "at rest" by the run's threshold, not in exact balance:
    # over seeds 2 and 3 and three builds of the narrow phase
    # the ratio of a section ran 0.944-1.062, that of the sums over the
    # three sections 0.964-1.037. Hence 8 % per section, 5 % on the sums.
    snap = equilibrium_snapshot(d)
    through, upstream = [], []
    for xs_star in (0.4, 0.6, 0.8):
        xs = j.edge_x_m + xs_star * (j.head_x_m - j.edge_x_m)
        through.append(section_force(snap["x"], snap["pair_i"], snap["pair_j"], snap["pair_force"], xs))
        upstream.append(snap["drag"][(snap["x"][:, 0] <= xs), 0].sum())
        assert through[-1] == pytest.approx(upstream[-1], rel=0.08, abs=0.02 * s["boom_force_N"])
    assert sum(through) == pytest.approx(sum(upstream), rel=0.05)
