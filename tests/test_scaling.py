"""Froude scaling (ticeboom/flume/scaling.py, docs/physics.md, "Froude scaling"):
every scene key has a dimension, scaling is undone by its inverse, the
scaled scene file reads back as the scaled case, and a scaled run is the
model run in other units: positions x lambda, forces x lambda^3, times
and speeds x lambda^(1/2)."""
import dataclasses
import math

import h5py
import numpy as np
import pytest

from ticeboom.cli import main
from ticeboom.errors import SceneError
from ticeboom.flume.flume import build_flume
from ticeboom.flume.measure import COVER_BIN, cover_extent, probe_thickness
from ticeboom.flume.run import run_case
from ticeboom.flume.scaling import DIMENSION, KEYS, scale_case, scale_scene_file, scene_keys
from ticeboom.flume.scenefile import TABLES, Case, case_from_dict, case_to_dict, load_case

LAM = 25.0


def small_case() -> Case:
    """A 3 m smooth channel without chaos: one loose row of three floes
    prefilled just upstream of the barrier, pushed onto it by the current,
    then (barrier removed) onto the boom 15 cm downstream; a floe fed every
    0.25 s at the entry (too far upstream to reach the row). dt 2 ms, 3.5 s."""
    return case_from_dict({
        "name": "small", "seed": 2,
        "channel": {"length": 3.0, "width": 0.6, "boom_x": 2.4, "barrier_upstream": 0.15,
                    "cover_upstream": 0.35, "walls": "smooth"},
        "water": {"cd1": 0.04, "vw1": 0.15, "cd2": 0.05, "vw2": 0.2},
        "ice": {"max_floes": 12},
        "boom": {"segments": 2, "sag": 0.2},
        "feed": {"start": "prefill", "prefill_spacing": 0.2, "rate": 4.0},
        "run": {"phase1_max": 1.3, "phase2_max": 2.0, "average": 0.5, "settle": 0.2, "rest_hold": 2.0},
        "numerics": {"dt": 2e-3},
        "output": {"snapshot_interval": 5.0, "probes": 50, "checkpoint_interval": 100.0}})


def test_every_scene_key_has_a_dimension():
    keys = scene_keys()
    assert set(keys) == set(KEYS), "a scene key without a Froude dimension (scaling.KEYS), or a stale entry"
    assert set(KEYS.values()) <= set(DIMENSION)
    # the dimensions that are not plain ratios
    assert KEYS["contact.kn"] == KEYS["boom.cable_stiffness"] == "stiffness"
    assert KEYS["contact.eta"] == KEYS["boom.cable_damping"] == "damping"
    assert DIMENSION["stiffness"] == 2 and DIMENSION["damping"] == 2.5 and DIMENSION["time"] == 0.5


def _close(a, b):
    if isinstance(a, float):
        return math.isclose(a, b, rel_tol=1e-13)
    return a == b


def test_scaling_is_undone_by_its_inverse():
    c = load_case("quick_rough")
    assert scale_case(c, 1) == c
    s = scale_case(c, LAM)
    assert s.ice.diameter == pytest.approx(LAM * c.ice.diameter, rel=1e-15)
    assert s.numerics.dt == pytest.approx(5 * c.numerics.dt, rel=1e-15)
    assert s.contact.kn == pytest.approx(LAM ** 2 * c.contact.kn, rel=1e-15)
    assert s.contact.eta == pytest.approx(LAM ** 2.5 * c.contact.eta, rel=1e-15)
    assert s.feed.rate == pytest.approx(c.feed.rate / 5, rel=1e-15)
    assert s.friction == c.friction and s.boom.density == c.boom.density and s.length_scale == LAM
    back = case_to_dict(scale_case(s, 1 / LAM))
    for t, v in case_to_dict(c).items():
        for k, x in (v.items() if isinstance(v, dict) else [(None, v)]):
            y = back[t][k] if k else back[t]
            assert _close(x, y), (t, k, x, y)


def test_scale_command_writes_the_scaled_scene(tmp_path, capsys):
    out = tmp_path / "qr25.toml"
    assert main(["scale", "quick_rough", "--factor", "25", "--out", str(out)]) == 0
    text = out.read_text()
    assert text.startswith("# Froude-scaled by lambda = 25 from ") and "quick_rough.toml" in text.splitlines()[0]
    read = load_case(out)
    assert read == dataclasses.replace(scale_case(load_case("quick_rough"), LAM), name="quick_rough_x25")
    for table in TABLES:
        assert f"[{table}]" in text


@pytest.mark.parametrize("factor", [0.0, -2.0, float("nan"), float("inf")])
def test_a_bad_factor_is_refused_naming_it(tmp_path, factor):
    with pytest.raises(SceneError, match="lambda > 0"):
        scale_scene_file("quick_rough", factor, tmp_path / "x.toml")
    assert main(["scale", "quick_rough", "--factor", str(factor), "--out", str(tmp_path / "x.toml")]) == 2


def test_an_unknown_scene_is_refused(tmp_path, capsys):
    assert main(["scale", "no_such_scene", "--factor", "25", "--out", str(tmp_path / "x.toml")]) == 2
    assert "scene = 'no_such_scene'" in capsys.readouterr().err


def test_the_built_scene_scales():
    """Every body, plane, segment and tether of the built flume: lengths x
    lambda, masses x lambda^3, stiffnesses x lambda^2 (the code's fixed
    lengths included: plate depths, the pool, the domain)."""
    c = load_case("quick_rough")
    a, b = build_flume(c)[0].freeze(), build_flume(scale_case(c, LAM))[0].freeze()
    for name, e in (("x", 1), ("R1", 1), ("R2", 1), ("mass", 3), ("inertia", 5), ("seg_a", 1), ("seg_b", 1),
                    ("seg_radius", 1), ("plane_point", 1), ("plane_depth", 1), ("domain_lo", 1), ("domain_hi", 1),
                    ("tether_k", 2), ("tether_c", 2.5), ("tether_rest", 1), ("tether_anchor", 1)):
        u, v = np.asarray(getattr(a, name)), np.asarray(getattr(b, name))
        big = u < 1e29 if name == "plane_depth" else np.ones(u.shape, bool)      # half-spaces stay 1e30
        np.testing.assert_allclose(v[big], LAM ** e * u[big], rtol=1e-12, atol=0, err_msg=name)
    assert (a.contact.kt_ratio, b.contact.kn, b.contact.eta) == (0.6, LAM ** 2 * 2000.0, pytest.approx(LAM ** 2.5 * 5.15))
    assert b.numerics.max_speed == 5 * a.numerics.max_speed and b.numerics.dt == pytest.approx(5 * a.numerics.dt)


def test_the_measurements_scale():
    """Cover extent (bins of 0.25 m x length_scale) and probed thickness of a
    jittered two-row layer: x lambda."""
    rng = np.random.default_rng(4)
    x = np.c_[rng.uniform(1.0, 2.0, 60), rng.uniform(0.1, 0.5, 60), rng.normal(0.0, 0.005, 60)]
    n = np.c_[rng.normal(0.0, 0.05, (60, 2)), np.ones(60)]
    e1 = cover_extent(x, 0.07, 0.6)
    e25 = cover_extent(LAM * x, LAM * 0.07, LAM * 0.6, bin_m=COVER_BIN * LAM)
    assert np.isfinite(e1.edge_x)
    assert (e25.edge_x, e25.head_x) == pytest.approx((LAM * e1.edge_x, LAM * e1.head_x), rel=1e-12)
    pts = np.c_[rng.uniform(1.0, 2.0, 40), rng.uniform(0.1, 0.5, 40)]
    h1 = probe_thickness(x, n, 0.0625, 0.0075, pts, 0.015)
    h25 = probe_thickness(LAM * x, n, LAM * 0.0625, LAM * 0.0075, LAM * pts, LAM * 0.015)
    assert np.isfinite(h1).sum() > 20
    np.testing.assert_allclose(h25, LAM * h1, rtol=1e-6)


SERIES = {"time": 0.5, "boom_force": 3, "wall_force": 3, "barrier_force": 3, "drag_force": 3,
          "mean_speed": 0.5, "cover_edge": 1, "cover_length": 1, "boom_heave": 1}
SNAPSHOT = {"x": 1, "v": 0.5, "contacts/pair_force": 3, "contacts/static_force": 3, "contacts/drag": 3,
            "contacts/pair_point": 1, "probes/thickness": 1}


def _read(d):
    with h5py.File(d / "run.h5") as f:
        series = {k: f[f"series/{k}"][()] for k in list(SERIES) + ["floes_active", "phase"]}
        snaps = [{k: f[f"snapshots/{s}/{k}"][()] for k in list(SNAPSHOT) + ["contacts/pair_i", "contacts/static_id"]
                  if f"snapshots/{s}/{k}" in f} for s in f["snapshots"]]
    return series, snaps


def _similar(u, v, e, what):
    """v = LAM^e u to 1e-6 of u's largest magnitude (NaN where u is NaN)."""
    u, v = np.asarray(u, float), np.asarray(v, float)
    assert u.shape == v.shape, what
    ok = np.isfinite(u)
    np.testing.assert_array_equal(ok, np.isfinite(v), err_msg=what)
    if ok.any() and (scale := np.abs(u[ok]).max()) == 0:
        np.testing.assert_array_equal(v[ok], 0.0, err_msg=what)
    elif ok.any():
        err = np.abs(v[ok] - LAM ** e * u[ok]).max() / (LAM ** e * scale)
        assert err <= 1e-6, f"{what}: {err:.2e} of {scale:.3g}"


@pytest.mark.filterwarnings("ignore::ticeboom.errors.StabilityWarning")   # dt 2 ms: loose floating ice
def test_a_scaled_run_is_the_model_run_in_other_units(tmp_path):
    """The small flume at lambda = 1 and 25 (dt 2 and 10 ms): the series'
    forces x lambda^3, lengths x lambda, times and speeds x lambda^(1/2),
    and the snapshots' positions, velocities and contact forces likewise,
    to 1e-6 of each quantity's largest value; the same floes fed, the same
    contacts, the same phases and stop."""
    c = small_case()
    s1 = run_case(c, tmp_path / "m", progress=False, render_final=False)
    s25 = run_case(scale_case(c, LAM), tmp_path / "p", progress=False, render_final=False)
    (a, snap_a), (b, snap_b) = _read(tmp_path / "m"), _read(tmp_path / "p")
    assert len(a["time"]) == len(b["time"]) > 20
    np.testing.assert_array_equal(a["floes_active"], b["floes_active"])
    np.testing.assert_array_equal(a["phase"], b["phase"])
    assert a["floes_active"][-1] > a["floes_active"][0] == 3           # prefilled, then fed
    assert np.abs(a["barrier_force"]).max() > 0.01 and np.abs(a["boom_force"]).max() > 0.01
    for k, e in SERIES.items():
        _similar(a[k], b[k], e, k)
    assert len(snap_a) == len(snap_b) == 3
    for sa, sb in zip(snap_a, snap_b):
        for k in ("contacts/pair_i", "contacts/static_id"):
            np.testing.assert_array_equal(sa.get(k), sb.get(k), err_msg=k)
        for k, e in SNAPSHOT.items():
            if k in sa:
                _similar(sa[k], sb[k], e, k)
    assert len(snap_a[1]["contacts/static_id"]) > 0 and len(snap_a[2]["contacts/pair_i"]) > 0  # barrier; a log
    assert s25["stop_reason"] == s1["stop_reason"]
    for k, e in (("boom_force_N", 3), ("wall_force_N", 3), ("barrier_force_N", 3), ("under_ice_drag_N", 3),
                 ("boom_force_per_width_N_m", 2), ("wall_force_per_width_N_m", 2), ("width_m", 1),
                 ("boom_heave_m", 1), ("H1_m", 1), ("H2_m", 1), ("length_m", 1)):
        _similar(s1[k], s25[k], e, k)
