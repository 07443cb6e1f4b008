"""`ticeboom bench`, the LAMMPS reference writer and the stability bisection.
Light: one small bench run in subprocesses, one tiny in-process scene."""
import json
import math
import re
import subprocess
import sys
from argparse import Namespace

import numpy as np

from ticeboom.tools import bench, lammps_ref, stability
from ticeboom.model.packs import dense_pack


def test_bench_json_keys():
    out = subprocess.run([sys.executable, "-m", "ticeboom.cli", "bench", "--json", "--sizes", "200", "--threads", "1",
                          "--steps", "20", "--settle", "10", "--kinds", "disk", "sphere"],
                         capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    r = json.loads(out.stdout)
    for key in ("machine", "cases", "lammps", "ratios", "physics_check", "paper_floe_steps_per_s", "settle"):
        assert key in r
    assert r["machine"]["cpu"] and r["machine"]["cpu_count"] >= 1
    kinds = sorted(c["kind"] for c in r["cases"])
    assert kinds == ["disk", "sphere"]
    for c in r["cases"]:
        for key in ("build_s", "first_step_s", "floe_steps_per_s", "peak_rss_mb", "rebuilds", "z_mean"):
            assert key in c and c[key] >= 0
        assert c["bodies"] == 200 and c["threads"] == 1
    assert set(r["ratios"]["disk_over_sphere"]) == {"n=200 t=1"}
    if isinstance(r["lammps"], list):                      # lmp installed: same pack, same physics
        lr = r["lammps"][0]
        assert lr["atoms"] == 200 and lr["steps"] == 20
        pc = r["physics_check"]["n=200 t=1"]
        assert abs(pc["z_mean_ticeboom"] - pc["z_mean_lammps"]) < 1e-3
        assert r["ratios"]["ticeboom_sphere_over_lammps"]["n=200 t=1"] > 0
    else:
        assert r["lammps"].startswith("skipped")


def test_lammps_skipped_with_note(monkeypatch, capsys):
    monkeypatch.setattr(lammps_ref.shutil, "which", lambda name: None)
    args = Namespace(json=True, sizes=[200], threads=[1], kinds=[], steps=5, settle=1, lammps=None)
    assert bench.main(args) == 0
    r = json.loads(capsys.readouterr().out)
    assert r["lammps"].startswith("skipped: LAMMPS not installed")
    assert r["lammps_note"] == r["lammps"]


def test_lammps_input_matches_pack(tmp_path):
    n = 50
    scene = dense_pack(n, sphere=True).freeze()
    inp = lammps_ref.write_inputs(n, tmp_path, steps=10, settle=5)
    data = (tmp_path / "data.pack").read_text()
    assert re.search(rf"^{n} atoms$", data, re.M)
    atoms = data.split("Atoms # sphere")[1].split()
    rows = np.array(atoms, float).reshape(n, 7)
    np.testing.assert_array_equal(rows[:, 4:7], scene.x)                        # exact positions
    np.testing.assert_allclose(rows[:, 3] * np.pi / 6 * rows[:, 2] ** 3, scene.mass, rtol=1e-12)
    text = inp.read_text()
    assert f"timestep {scene.numerics.dt!r}" in text
    assert f"neighbor {scene.numerics.skin!r} bin" in text
    kn, m, eta = scene.contact.kn, scene.mass[0], scene.contact.eta
    pair = re.search(r"pair_style gran/hooke/history (\S+) (\S+) (\S+) (\S+) (\S+) (\S+)", text).groups()
    assert float(pair[0]) == kn and float(pair[1]) == scene.contact.kt_ratio * kn
    assert math.isclose(float(pair[2]), eta / (0.5 * m), rel_tol=1e-12)          # gamma_n = eta / m_eff
    walls = re.findall(r"wall/gran hooke/history (\S+) \S+ (\S+) .* (\w)plane", text)
    assert sorted(w[2] for w in walls) == ["x", "y", "z"]
    assert all(math.isclose(float(g), eta / m, rel_tol=1e-12) for _, g, _ in walls)
    assert text.count("run ") == 2


# largest stable dt of stability.SCENES["disk_pack"] measured by `ticeboom stability`
# (docs/results/stability.json): 1.63 ms, against 2 sqrt(m/k_n) = 20.1 ms
DISK_PACK_DT_MAX = 1.63e-3


def test_stability_bisection_and_guard():
    """The 2-layer disk pack: a short bisection lands within a factor 2 of the
    measured limit, and far above it the guard stops the run with its message."""
    factory, T, _ = stability.SCENES["disk_pack"]
    est = stability.estimates(factory(1e-4).freeze())
    assert math.isclose(est["centre"], 2 * math.sqrt(factory(1e-4).freeze().mass.min() / 2000.0))
    sim = factory(1e-3).build()
    snap = stability.snapshot(sim)
    lo, hi = 0.05 * est["centre"], 0.25 * est["centre"]
    first = stability.trial(sim, snap, lo, T)
    assert stability.stable(first)
    for _ in range(4):
        mid = math.sqrt(lo * hi)
        if stability.stable(stability.trial(sim, snap, mid, T)):
            lo = mid
        else:
            hi = mid
    assert DISK_PACK_DT_MAX / 2 <= lo <= 2 * DISK_PACK_DT_MAX
    far = stability.trial(sim, snap, 8 * DISK_PACK_DT_MAX, T)
    assert far["reason"] == "guard"
    assert far["message"].startswith("step ") and ("numerics.max_speed" in far["message"]
                                                    or "numerics.max_overlap" in far["message"])
    again = stability.trial(sim, snap, 0.05 * est["centre"], T)   # the snapshot restores the run exactly
    assert again["balance_error"] == first["balance_error"] and again["growth"] == first["growth"]


def test_kernel_cache_folder_is_per_source_version(monkeypatch):
    # Compiled kernels are cached per version of the package source, so a
    # kernel cached by other code is never loaded; the user's own
    # TI_OFFLINE_CACHE_FILE_PATH wins.
    from ticeboom import runtime
    monkeypatch.delenv("TI_OFFLINE_CACHE_FILE_PATH", raising=False)
    a = runtime.kernel_cache_dir()
    assert a == runtime.kernel_cache_dir() and "ticeboom-" in a and len(a.rsplit("-", 1)[1]) == 12
    monkeypatch.setenv("TI_OFFLINE_CACHE_FILE_PATH", "/tmp/mine")
    assert runtime.kernel_cache_dir() is None


def test_kernel_cache_is_on_unless_turned_off(monkeypatch):
    from ticeboom import runtime
    monkeypatch.delenv("TICEBOOM_KERNEL_CACHE", raising=False)
    monkeypatch.delenv("TI_OFFLINE_CACHE_FILE_PATH", raising=False)
    o = runtime.kernel_cache_options()
    assert o["offline_cache"] is True and "ticeboom-" in o["offline_cache_file_path"]
    monkeypatch.setenv("TICEBOOM_KERNEL_CACHE", "0")
    assert runtime.kernel_cache_options() == {"offline_cache": False}


def test_thread_scaling_reports_speedups_measured_in_one_run():
    from ticeboom.tools.bench import SCALING_WORK, scaling
    r = scaling((1, 2), launches=3)                # each thread count in its own process
    assert [c["threads"] for c in r["cases"]] == [1, 2]
    assert set(r["speedup"]["1"]) == {str(m) for m in SCALING_WORK}
    assert all(v == 1.0 for v in r["speedup"]["1"].values())
    # a ratio of two timings of 3 launches each: on a loaded 2-core machine
    # (the other test worker busy) it has exceeded 4
    assert all(0.0 < v < 50.0 and np.isfinite(v) for v in r["speedup"]["2"].values())
    assert r["machine"]["cpu_count"] >= 1


def test_profile_sees_the_stages():
    # the profile runs one launch per step: a fused launch of many steps
    # would show as one kernel, all of it "other"
    out = subprocess.run([sys.executable, "-m", "ticeboom.tools.bench", "profile", "sphere", "200", "20", "10", "1"],
                         capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    r = json.loads(out.stdout.strip().splitlines()[-1])
    st = r["no_loads"]["stages_s"]
    assert r["one_launch_per_step"] and st["contacts"] > 0 and st["motion"] > 0
    assert st["contacts"] + st["motion"] > st["other"]


def test_bench_energy_bookkeeping_flag():
    out = subprocess.run([sys.executable, "-m", "ticeboom.tools.bench", "sphere", "100", "5", "5", "1", "1", "1"],
                         capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    on = json.loads(out.stdout.strip().splitlines()[-1])
    assert on["energy_bookkeeping"] is True and math.isfinite(on["energy_balance_error"])
    off = bench.bench_pack(100, True).numerics
    assert off.energy_bookkeeping is False       # the bench's default, as LAMMPS


def test_lammps_rounds_alternate_and_spread(monkeypatch, capsys):
    """With LAMMPS the sphere case and the reference alternate run by run;
    the ratio is best over best and the rounds' own ratios give its spread."""
    calls = []
    rates = iter([1.0e6, 1.4e6, 1.2e6])            # ticeboom, one per round
    lrates = iter([1.0e6, 2.0e6, 1.25e6])           # LAMMPS, one per round

    def fake_case(kind, n, steps, settle, th, repeat=1, cold=False, energy=False):
        calls.append(("ticeboom", kind, repeat))
        return dict(kind=kind, bodies=n, threads=th, floe_steps_per_s=next(rates), step_us=1.0, build_s=0.1,
                    first_step_s=0.1, rebuilds=0, contacts=0, peak_rss_mb=1.0, z_mean=0.1, ke_translation=0.0,
                    ke_rotation=0.0)

    def fake_lammps(n, steps, settle, procs=1, lmp=None, repeat=1):
        calls.append(("lammps", "sphere", repeat))
        return dict(bodies=n, threads=procs, particle_steps_per_s=next(lrates), atoms=n, steps=steps, loop_s=1.0,
                    neighbor_builds=0, z_mean=0.1, ke_translation=0.0, ke_rotation=0.0)

    monkeypatch.setattr(bench, "_subprocess_case", fake_case)
    monkeypatch.setattr(bench, "lammps_note", lambda want: ("/usr/bin/lmp", None))
    monkeypatch.setattr(lammps_ref, "run_lammps", fake_lammps)
    args = Namespace(json=True, sizes=[200], threads=[1], kinds=["sphere"], steps=5, settle=1, lammps=True,
                     repeat=3)
    assert bench.main(args) == 0
    r = json.loads(capsys.readouterr().out)
    assert [c[0] for c in calls] == ["ticeboom", "lammps"] * 3 and all(c[2] == 1 for c in calls)
    assert math.isclose(r["ratios"]["ticeboom_sphere_over_lammps"]["n=200 t=1"], 1.4e6 / 2.0e6)
    sp = r["ratios"]["ticeboom_sphere_over_lammps_spread"]["n=200 t=1"]
    assert sp["rounds"] == 3 and math.isclose(sp["round_min"], 0.7) and math.isclose(sp["round_max"], 1.0)
    assert "3 rounds" in bench.markdown(r)


def test_bench_flume_times_a_scene_cold_and_cached():
    # the quick rough scene with both phases cut to 6 s: two processes, one private kernel cache
    out = subprocess.run([sys.executable, "-m", "ticeboom.cli", "bench", "--json", "--flume", "quick_rough",
                          "--flume-span", "6", "--threads", "1"], capture_output=True, text=True, timeout=900)
    assert out.returncode == 0, out.stderr[-2000:]
    r = json.loads(out.stdout)
    assert r["threads"] == 1 and r["span_s"] == 6.0 and set(r["runs"]) == {"cold", "cached"}
    cold, cached = r["runs"]["cold"], r["runs"]["cached"]
    for run in (cold, cached):
        assert run["sim_time_s"] == cold["sim_time_s"] and run["floes_fed"] == cold["floes_fed"] > 0
        assert 0 < run["wall_time_s"] <= run["process_wall_s"]
        assert run["sim_s_per_s"] == run["sim_time_s"] / run["wall_time_s"]
        assert "first_interval" in run["wall_time_by_stage_s"]
    assert cached["boom_force_N"] == cold["boom_force_N"]                  # the same run, bit for bit
    first = lambda run: run["wall_time_by_stage_s"]["first_interval"]["engine_s"]  # noqa: E731
    assert first(cached) < first(cold)                                     # the kernels came from the cache
    assert r["compile_s"] == first(cold) - first(cached) > 0
    rest = lambda run: run["wall_time_s"] - first(run)  # noqa: E731
    assert r["rest_cold_over_cached"] == rest(cold) / rest(cached)


def test_bench_flume_reports_a_scene_that_fails_to_load():
    out = subprocess.run([sys.executable, "-m", "ticeboom.cli", "bench", "--flume", "quick_rough",
                          "--flume-span", "-1", "--threads", "1"], capture_output=True, text=True, timeout=300)
    assert out.returncode == 1 and "run.phase1_max" in out.stderr, out.stderr[-2000:]
