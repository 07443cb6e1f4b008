"""The CRREL flume's scene: scene files and their validation, the boom's
layout and its tethers, the flume's walls and cylinders, the edge rule,
and the feed (floes activated and removed, random entries)."""
from pathlib import Path

import numpy as np
import pytest

from flume_helpers import short_flume
from ticeboom import SceneBuilder, SceneError
from ticeboom.engine.buoyancy_tables import draft_flat
from ticeboom.flume.flume import boom_layout, build_flume
from ticeboom.model.materials import PAPER_R1, PAPER_R2, add_paper_materials
from ticeboom.analysis.paper_data import TABLE4
from ticeboom.flume.flume import random_entries
from ticeboom.flume.scenefile import case_from_dict, load_case

SCENES = Path(__file__).resolve().parents[1] / "scenes"


def test_every_scene_file_loads_and_matches_its_name():
    files = sorted(SCENES.glob("*.toml"))
    names = {p.stem for p in files}
    assert {"crrel_rough_q043", "crrel_rough_q053", "crrel_rough_q058", "crrel_smooth_q043",
            "crrel_smooth_q053", "crrel_smooth_q058", "quick_rough", "quick_smooth"} <= names
    for p in files:
        c = load_case(p)
        assert c.name == p.stem
        if p.stem.startswith("crrel"):
            q = int(p.stem[-3:]) / 1000
            # smooth 0.058 has no Table 4 row (nothing came to rest): it uses the
            # rough-wall experiment's drag at the same discharge
            walls = "rough" if p.stem == "crrel_smooth_q058" else c.channel.walls
            exp = [r for r in TABLE4 if r["discharge"] == q and r["walls"] == walls
                   and r["source"] == "experiment"][0]
            assert (c.water.cd1, c.water.cd2, c.water.vw1, c.water.vw2) == (exp["Cd1"], exp["Cd2"], exp["Vw1"],
                                                                           exp["Vw2"])
            assert c.channel.length == 36.6 and c.channel.width == 1.95
        if c.water.area == "section":
            # w dx: one Eq. 4 section boundary at the boom's apex, so that no section straddles the boom
            assert c.water.section_origin == pytest.approx(c.channel.boom_x + c.boom.sag, abs=1e-12), p.stem


@pytest.mark.parametrize("d, field", [
    ({"chanel": {}}, "chanel"),
    ({"channel": {"lenght": 3}}, "channel.lenght"),
    ({"channel": {"width": "wide"}}, "channel.width"),
    ({"channel": {"width": -1.0}}, "channel.width"),
    ({"channel": {"walls": "bumpy"}}, "channel.walls"),
    ({"water": {"cd2": -0.1}}, "water.cd2"),
    ({"ice": {"max_floes": 2.5}}, "ice.max_floes"),
    ({"feed": {"start": "pour"}}, "feed.start"),
    ({"run": {"fail_fraction": 2.0}}, "run.fail_fraction"),
    ({"seed": -3}, "seed"),
    ({"channel": {"boom_x": 40.0}}, "channel.barrier_upstream"),
    ({"channel": {"cover_upstream": 3.0}}, "channel.cover_upstream"),
    ({"numerics": {"dt": float("nan")}}, "numerics.dt"),
    ({"friction": {"edge_rule": "any"}}, "friction.edge_rule"),
    ({"water": {"section_origin": -0.5}}, "water.section_origin"),
    ({"water": {"section_origin": 99.0}}, "water.section_origin"),
    ({"water": {"section_origin": "boom"}}, "water.section_origin"),
    ({"water": {"cover_fraction": 1.5}}, "water.cover_fraction"),
    ({"water": {"cover_fraction": 0.0}}, "water.cover_fraction"),
])
def test_bad_scene_values_name_the_field(d, field):
    with pytest.raises(SceneError) as e:
        case_from_dict(d, source="x.toml")
    assert e.value.field == field
    assert "x.toml" in str(e.value)


def test_bad_toml_and_missing_file(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text("[channel\nwidth = 1")
    with pytest.raises(SceneError, match="valid TOML"):
        load_case(p)
    with pytest.raises(SceneError, match="existing"):
        load_case(tmp_path / "none.toml")


def test_boom_fits_the_arc_and_too_little_sag_is_refused():
    c = load_case(SCENES / "crrel_rough_q043.toml")
    ends, half, r, (a0, a1) = boom_layout(c)
    assert len(ends) == 7 and half == pytest.approx(0.1385) and r == pytest.approx(0.014)
    for p, q in ends:                      # core length preserved up to the arc-vs-chord difference
        assert np.linalg.norm(q - p) == pytest.approx(2 * half, rel=5e-3)
    assert a0[1] == 0 and a1[1] == pytest.approx(1.95)
    assert max(p[0] for p, _ in ends) == pytest.approx(26.7 + c.boom.sag, abs=0.01)
    with pytest.raises(SceneError, match="boom.sag"):
        boom_layout(case_from_dict({"boom": {"sag": 0.3}}))


def _tether_scene(k=1000.0, c=0.0, rest=0.3, x0=0.35):
    sb = SceneBuilder(gravity=(0, 0, 0))
    add_paper_materials(sb)
    b = sb.add_floes([[x0, 0, 0]], PAPER_R1, PAPER_R2)[0]
    sb.add_tether((0.0, 0.0, 0.0), int(b), k, rest, c, name="cell")
    sb.set_domain((-1, -1, -1), (1, 1, 1))
    return sb.build()


def test_tether_pulls_never_pushes_and_its_anchor_measures_the_pull():
    sim = _tether_scene(x0=0.35)                       # stretched 5 cm
    L = sim.advance(1)
    f = L[0][sim.static_names().index("cell")]
    assert f[0] == pytest.approx(1000 * 0.05, rel=1e-6) and abs(f[1]) < 1e-12
    sim2 = _tether_scene(x0=0.25)                      # 5 cm slack: no force
    L2 = sim2.advance(50)
    assert np.allclose(L2[:, sim2.static_names().index("cell")], 0.0)
    assert np.allclose(sim2.state()["x"][0], [0.25, 0, 0])


def test_undamped_tether_conserves_energy():
    sim = _tether_scene(x0=0.33)
    for _ in range(10):
        sim.advance(100)
    e = sim.energy()
    assert e.elastic_tether > 0 or e.kinetic_translation > 0
    assert e.balance_error < 2e-3


def test_activated_and_removed_floes_keep_the_energy_balance_closed():
    sb = SceneBuilder()
    add_paper_materials(sb)
    zc = draft_flat(PAPER_R1, PAPER_R2)
    x = np.array([[0.2 * k, 0.5, zc] for k in range(6)])
    idx = sb.add_floes(x, PAPER_R1, PAPER_R2, active=np.array([True, True, False, False, False, False]))
    sb.set_water(cd=0.05, vw=0.1, width=1.0, x_range=(-1, 3))
    sb.set_domain((-1, 0, -0.3), (3, 1, 0.3))
    sim = sb.build()
    sim.advance(200)
    with pytest.raises(SceneError, match="waiting"):
        sim.activate([0], [[0, 0.5, zc]])
    with pytest.raises(SceneError, match="in the run"):
        sim.deactivate(idx[[3]])
    sim.activate(idx[2:5], x[2:5] + [0.5, 0, 0], v=[[0.1, 0, 0]] * 3)
    s = sim.state()
    assert np.array_equal(s["x"][idx[2:5]], x[2:5] + [0.5, 0, 0]) and np.all(s["v"][idx[2:5], 0] == 0.1)
    assert np.all(sim.body_a.to_numpy()[idx[2:5]] == 0.0)
    sim.advance(500)
    sim.deactivate(idx[[0]])
    assert sim.body_sec.to_numpy()[idx[0]] == -1 and sim.body_e_buoy.to_numpy()[idx[0]] == 0.0
    sim.advance(300)
    assert sim.active().tolist() == [False, True, True, True, True, False]
    assert sim.energy().balance_error < 0.02
    s = sim.state()                          # one block read: the fields' own arrays, bit for bit
    for k, f in (("x", sim.body_x), ("v", sim.body_v), ("q", sim.body_q), ("w", sim.body_w),
                 ("drag", sim.body_f_drag)):
        assert np.array_equal(s[k], f.to_numpy()), k
    assert s["active"].dtype == bool and s["active"].tolist() == sim.active().tolist()
    assert np.any(s["drag"][:, 0] > 0)


def test_build_flume_counts_walls_and_cylinders():
    c = case_from_dict(short_flume("rough"))
    sb, lay = build_flume(c)
    n_cyl = sum(1 for w in lay.wall_names if w.startswith("cyl_"))
    assert n_cyl > 2 * int(6.0 / 0.21) - 12 and lay.prefilled > 80
    sb2, lay2 = build_flume(case_from_dict(short_flume("smooth")))
    assert lay2.wall_names == ["wall_left", "wall_right"]


@pytest.mark.parametrize("origin, x0", [(0.0, 0.0), (2.0, 0.0), (5.13, -0.87), (0.4, -0.6)])
def test_eq4_sections_tile_the_channel_with_a_boundary_at_the_origin(origin, x0):
    d = short_flume("smooth")
    d["water"] = dict(d.get("water", {}), section_origin=origin)
    sb, _ = build_flume(case_from_dict(d))
    w = sb._water
    assert w.x_range[0] == pytest.approx(x0, abs=1e-12) and w.x_range[0] <= 0.0
    k = (origin - w.x_range[0]) / w.dx
    assert k == pytest.approx(round(k), abs=1e-9)          # a boundary at the origin


def test_section_origin_apex_is_the_boom_apex_and_follows_an_override(tmp_path):
    p = tmp_path / "s.toml"
    p.write_text('name = "s"\n[channel]\nboom_x = 30.0\n[water]\nsection_origin = "apex"\n[boom]\nsag = 0.5\n')
    assert load_case(p).water.section_origin == 30.5
    assert load_case(p, {"boom.sag": 0.8, "channel.boom_x": 31.0}).water.section_origin == pytest.approx(31.8)
    assert load_case(p, {"water.section_origin": 3.0}).water.section_origin == 3.0


def test_scene_file_edge_rule_reaches_the_contact_law():
    from ticeboom import EdgeRule
    d = short_flume("smooth")
    assert build_flume(case_from_dict(d))[0].contact.edge_rule == EdgeRule.BOTH        # the code default
    d["friction"] = {"edge_rule": "either"}
    assert build_flume(case_from_dict(d))[0].contact.edge_rule == EdgeRule.EITHER


def test_random_feed_entries_are_seeded_inside_the_width_and_clear_of_each_other():
    near = np.array([[0.30, 0.50], [0.32, 1.20]])
    a = random_entries(np.random.default_rng(7), near, 0.3, 0.075, 1.875, 0.15, 10)
    b = random_entries(np.random.default_rng(7), near, 0.3, 0.075, 1.875, 0.15, 10)
    assert np.array_equal(a, b) and 1 <= len(a) <= 10
    assert np.all((a[:, 1] >= 0.075) & (a[:, 1] <= 1.875)) and np.all(np.abs(a[:, 0] - 0.3) <= 0.004)
    d = np.hypot(*(a[:, None, :] - a[None, :, :]).transpose(2, 0, 1)) + np.eye(len(a))
    assert d.min() > 0.15                                     # clear of each other
    assert np.hypot(*(a[:, None, :] - near[None]).transpose(2, 0, 1)).min() > 0.15   # and of the floes there
    ys = np.concatenate([random_entries(np.random.default_rng(s), np.zeros((0, 2)), 0.3, 0.075, 1.875, 0.15,
                                        1)[:, 1] for s in range(400)])
    assert abs(ys.mean() - 0.975) < 0.06 and ys.min() < 0.2 and ys.max() > 1.75   # uniform, not on lanes
    assert len(random_entries(np.random.default_rng(1), near, 0.3, 0.075, 1.875, 0.15, 0)) == 0


def test_river_scene_is_the_flume_case_at_prototype_scale_with_river_ice():
    # scenes/missouri_boom.toml: the Froude image (lambda = 25) of crrel_rough_q043 but for
    # what its comments list: Missouri River ice, cylinders of its D50, Eq. 4 on the
    # covered area (sections from the inlet), its time step, the pool size and mu_w stated
    # (the rough-wall default)
    from ticeboom.flume.scaling import scale_case
    from ticeboom.flume.scenefile import case_to_dict
    from ticeboom.model.floesizes import floe_sizes
    river = case_to_dict(load_case(SCENES / "missouri_boom.toml"))
    image = case_to_dict(scale_case(load_case(SCENES / "crrel_rough_q043.toml"), 25.0))
    differs = {("channel", "cylinder_diameter"), ("channel", "cylinder_spacing"), ("water", "area"),
               ("water", "section_origin"), ("numerics", "dt"), ("ice", "distribution"), ("ice", "max_floes"), ("friction", "wall")}
    for sec, tab in image.items():
        if not isinstance(tab, dict):
            continue
        for k, v in tab.items():
            if (sec, k) in differs or sec == "ice" and k in ("diameter", "thickness"):
                continue
            assert river[sec][k] == (pytest.approx(v, rel=1e-9) if isinstance(v, float) else v), (sec, k)
    assert river["length_scale"] == 25.0 and river["ice"]["distribution"] == "missouri_river"
    assert river["friction"]["wall"] == 1.0 and image["friction"]["wall"] < 0       # the rough-wall default, stated
    c = load_case(SCENES / "missouri_boom.toml")
    d = floe_sizes(c.ice, c.length_scale).d
    assert np.median(np.unique(d)) == pytest.approx(3.0, rel=0.15)                   # Table 1: D50 = 3 m
    assert river["channel"]["cylinder_diameter"] == 3.0 and river["channel"]["cylinder_spacing"] == 4.5
