"""Floe-size distributions (ticeboom.model.floesizes): the quantile fit and its
classes, seeded draws, the uniform default, and unequal floes in the
measurements, the buoyancy tables and the contacts."""
import numpy as np
import pytest

import ticeboom as tb
from flume_helpers import short_flume
from physics_helpers import builder
from ticeboom.engine.buoyancy_tables import draft_flat
from ticeboom.model.floesizes import PRESETS, TwoPieceLogNormal, floe_sizes
from ticeboom.flume.flume import build_flume
from ticeboom.model.materials import PAPER_R1, PAPER_R2, add_paper_materials
from ticeboom.flume.measure import cover_extent, planar_area, probe_thickness
from ticeboom.flume.flume import random_entries
from ticeboom.flume.scenefile import case_from_dict
from ticeboom.engine.shapes import disk_mass_properties


def flume_case(ice: dict, seed: int = 3, start: str = "prefill"):
    d = short_flume("rough")
    d["ice"] = dict(d["ice"], **ice)
    d["seed"] = seed
    d["feed"] = {"start": start, "prefill_spacing": 0.23}
    return case_from_dict(d)


@pytest.mark.parametrize("preset", ["crrel_model_ice", "missouri_river"])
def test_quantile_fit_reproduces_d15_d50_d85_within_the_class_quantisation(preset):
    v = PRESETS[preset]
    q = {0.15: v["d15"], 0.5: v["d50"], 0.85: v["d85"]}
    fit = TwoPieceLogNormal.through(v["d15"], v["d50"], v["d85"])
    for p, d in q.items():                               # the fit passes through all three
        assert fit.quantile(p) == pytest.approx(d, rel=1e-12)
    ls = v["at_scale"]                                    # the sizes as Table 1 states them
    ice = case_from_dict({"ice": {"distribution": preset, "classes": 8, "thickness_classes": 1},
                          "channel": {"width": 30.0, "depth": 2.0 * ls, "walls": "smooth"}, "length_scale": ls,
                          "feed": {"start": "feed"}, "numerics": {"check_dt": False}}).ice
    sizes = floe_sizes(ice, ls)
    levels = np.unique(sizes.d)
    assert len(levels) == 8 and levels.min() >= v["d15"] / 2 and levels.max() <= 2 * v["d85"]
    drawn = sizes.d[sizes.draw_classes(40_000, seed=1)]
    for p, d in q.items():
        k = int(np.searchsorted(levels, np.quantile(drawn, p, method="inverted_cdf")))
        assert levels[max(k - 1, 0)] <= d <= levels[min(k + 1, 7)], (p, d, levels)   # within a class of it
    h = np.unique(floe_sizes(ice, ls).h)
    assert h == pytest.approx([v["thickness"] / np.sqrt(1 + v["thickness_cv"] ** 2)], rel=1e-12)   # the median


def test_a_preset_holds_at_its_own_scale_and_scales_with_the_scene():
    ice = case_from_dict({"ice": {"distribution": "missouri_river"}, "feed": {"start": "feed"}}).ice
    model, river = floe_sizes(ice, 1.0), floe_sizes(ice, 25.0)       # the flume at 1:25 and the river
    assert model.d * 25 == pytest.approx(river.d, rel=1e-12) and model.h * 25 == pytest.approx(river.h, rel=1e-12)
    fit = TwoPieceLogNormal.through(1.0, 3.0, 7.0)
    assert np.unique(river.d) == pytest.approx(fit.classes(8), rel=1e-12)
    ice = case_from_dict({"ice": {"distribution": "crrel_model_ice"}, "feed": {"start": "feed"}}).ice
    assert np.unique(floe_sizes(ice, 25.0).d) == pytest.approx(25 * np.unique(floe_sizes(ice, 1.0).d), rel=1e-12)


def test_thickness_classes_have_the_mean_and_spread_of_the_log_normal():
    fit = TwoPieceLogNormal.of_mean(0.015, 0.05)
    h = fit.classes(64)
    assert h.mean() == pytest.approx(0.015, rel=2e-3) and h.std() / h.mean() == pytest.approx(0.05, rel=0.05)
    assert TwoPieceLogNormal.of_mean(0.015, 0.0).classes(3) == pytest.approx([0.015] * 3, rel=0, abs=0)


def test_same_seed_same_floes_another_seed_other_floes():
    ice = {"distribution": "crrel_model_ice", "classes": 4, "thickness_classes": 2}
    _, a = build_flume(flume_case(ice, seed=3))
    _, b = build_flume(flume_case(ice, seed=3))
    _, c = build_flume(flume_case(ice, seed=4))
    assert np.array_equal(a.R1, b.R1) and np.array_equal(a.R2, b.R2) and np.array_equal(a.zc_floe, b.zc_floe)
    assert not np.array_equal(a.R1, c.R1)
    assert len(np.unique(a.R1 + 1j * a.R2)) == 8                     # all eight classes in a pool of 400
    counts = np.bincount(a.size_class, minlength=8)
    assert counts.sum() == 400 and counts.min() > 20
    rep = a.sizes.report(a.size_class, a.size_class[:150])              # summary.json's floe_sizes
    assert rep["distribution"] == "crrel_model_ice" and len(rep["classes"]) == 8
    assert [k["pool"] for k in rep["classes"]] == counts.tolist() and sum(k["fed"] for k in rep["classes"]) == 150
    assert rep["classes"][0]["d_m"] == pytest.approx(2 * (a.sizes.R1[0] + a.sizes.R2[0]))


def test_feed_entries_keep_each_floe_clear_by_its_own_radius():
    near = np.array([[0.30, 0.50], [0.31, 1.20]])
    near_r = np.array([0.1, 0.03])
    r = np.tile([0.03, 0.1], 10)                                       # small and large floes to place, in turn
    wall = 0.075
    for seed in range(20):
        p = random_entries(np.random.default_rng(seed), near, 0.3, wall + r + 0.005, 1.95 - wall - r - 0.005,
                           0.01, len(r), near_radius=near_r, radius=r)
        k = len(p)
        assert k >= 3
        rk = r[:k]                                                      # the k-th point is the k-th floe's
        assert np.all(p[:, 1] - rk >= wall + 0.005) and np.all(p[:, 1] + rk <= 1.95 - wall - 0.005)
        d = np.hypot(*(p[:, None] - p[None]).transpose(2, 0, 1)) + 10 * np.eye(k)
        assert np.all(d > rk[:, None] + rk[None] + 0.01)
        dn = np.hypot(*(p[:, None] - near[None]).transpose(2, 0, 1))
        assert np.all(dn > rk[:, None] + near_r[None] + 0.01)


def test_distribution_off_gives_the_uniform_floes_bit_for_bit():
    sb0, lay0 = build_flume(flume_case({}))
    sb1, lay1 = build_flume(flume_case({"distribution": "uniform"}))
    s0, s1 = sb0.freeze(), sb1.freeze()
    for k in ("R1", "R2", "mass", "inertia", "x", "active"):
        assert np.array_equal(getattr(s0, k), getattr(s1, k)), k
    R1, R2 = 0.5 * 0.14 - 0.5 * 0.015, 0.5 * 0.015
    assert R1 == PAPER_R1 and R2 == PAPER_R2
    f = lay0.floes
    assert np.all(s0.R1[f] == R1) and np.all(s0.R2[f] == R2)
    assert np.all(s0.mass[f] == disk_mass_properties(R1, R2, 920.0).mass)
    assert np.all(lay0.zc_floe == draft_flat(R1, R2, 920.0, 1000.0))
    assert len(lay0.sizes.d) == 1 and np.all(lay0.size_class == 0)
    # the size stream is the sizes' own: with sizes whose largest floe is the
    # uniform one, the prefill layer (jittered by the scene's stream) is the same
    sb2, lay2 = build_flume(flume_case({"distribution": "sizes", "sizes": [[0.14, 0.015], [0.09, 0.012]]}))
    s2 = sb2.freeze()
    pre = lay0.floes[:lay0.prefilled]
    assert lay2.prefilled == lay0.prefilled and np.array_equal(s2.x[pre, :2], s0.x[pre, :2])
    assert not np.array_equal(s2.R1[f], s0.R1[f])


def test_two_stacked_floes_of_different_thickness_read_their_summed_thickness():
    rp = 0.015
    thin, thick = (0.05, 0.005), (0.08, 0.009)              # (R1, R2) [m]: h = 10 and 18 mm
    z_top = draft_flat(*thick)
    x = np.array([[0.0, 0.0, z_top], [0.02, 0.01, z_top - thick[1] - thin[1]]])   # the thin floe below, touching
    pts = np.random.default_rng(2).uniform(-0.02, 0.02, (200, 2)) + [0.01, 0.005]
    h = probe_thickness(x, np.tile([0.0, 0.0, 1.0], (2, 1)), [thick[0], thin[0]], [thick[1], thin[1]], pts, rp)
    assert np.abs(h - 2 * (thick[1] + thin[1])).max() < 1e-4
    # the same floes apart: each reads its own thickness
    x[1, :2] = [0.5, 0.0]
    h2 = probe_thickness(x, np.tile([0.0, 0.0, 1.0], (2, 1)), [thick[0], thin[0]], [thick[1], thin[1]],
                         np.array([[0.0, 0.0], [0.5, 0.0]]), rp)
    assert h2 == pytest.approx([0.018, 0.010], abs=1e-4)


def test_cover_extent_counts_each_floe_by_its_own_area():
    x = np.c_[np.linspace(0.0, 0.2, 20), np.zeros(20), np.zeros(20)]
    rho = np.where(np.arange(20) % 2, 0.04, 0.08)
    assert planar_area(rho) == pytest.approx(10 * np.pi * (0.04 ** 2 + 0.08 ** 2), rel=1e-12)
    e = cover_extent(x, rho, 1.0)                                # one bin, 1.005 covered: the rims bound it
    assert e.head_x == (x[:, 0] + rho).max() == x[18, 0] + 0.08 and e.edge_x == -0.08
    assert np.isnan(cover_extent(x, 0.01, 1.0).edge_x)          # small floes: 20 of them are not a cover


def test_small_and_large_floe_side_by_side_float_at_their_own_drafts():
    small, large = (0.035, 0.005), (0.085, 0.0095)            # (R1, R2): d = 80 and 189 mm, h = 10 and 19 mm
    zc = [draft_flat(*small), draft_flat(*large)]
    assert zc[1] - zc[0] < -3e-3                               # the thick floe floats much deeper
    sb = tb.SceneBuilder(numerics=tb.Numerics(dt=1e-3))
    add_paper_materials(sb)
    sb.set_water(cd=1.0, vw=0.0, width=1.0, x_range=(-1.0, 2.0))
    x = np.array([[0.2, 0.5, zc[0] + 2e-3], [0.2 + 0.04 + 0.095 + 0.01, 0.5, zc[1] - 2e-3],
                  [0.7, 0.5, zc[0] - 1e-3]])                   # a third floe of the small shape
    sb.add_floes(x, [small[0], large[0], small[0]], [small[1], large[1], small[1]])
    sim = sb.build()
    assert len(sim._tables) == 2 and sim._body_shape.tolist() == [0, 1, 0]    # a table per shape, shared
    sim.advance(3000, loads=False)
    z = []
    for _ in range(100):
        sim.advance(10, loads=False)
        z.append(sim.state()["x"][:, 2])
    z = np.mean(z, axis=0)
    assert z == pytest.approx([zc[0], zc[1], zc[0]], abs=6e-5)


def test_small_floe_pushed_against_a_big_one_overlaps_as_the_closed_form():
    # gravity along -x: the small floe rests on the big one's rim, the big one on
    # a wall; each contact carries the weight above it, so the overlaps are
    # m_small g / k_n and (m_small + m_big) g / k_n (linear normal spring, Eq. 1)
    g, kn = 9.81, 2000.0
    small, big = (0.03, 0.005), (0.08, 0.009)                # (R1, R2) [m]
    ms, mb = (disk_mass_properties(a, b, 920.0).mass for a, b in (small, big))
    sb = builder(dt=5e-4, kn=kn, gravity=(-g, 0, 0))
    sb.add_plane((0, 0, 0), (1, 0, 0), "wall", name="wall")
    rb, rs = sum(big), sum(small)
    sb.add_floes([[rb + 1e-3, 0, 0], [2 * rb + rs + 3e-3, 0, 0]], [big[0], small[0]], [big[1], small[1]])
    sim = sb.build()
    sim.advance(8000, loads=False)
    x = sim.state()["x"][:, 0]
    d_wall, d_pair = (ms + mb) * g / kn, ms * g / kn
    assert x[0] == pytest.approx(rb - d_wall, abs=2e-6)
    assert x[1] - x[0] == pytest.approx(rb + rs - d_pair, abs=2e-6)
    c = sim.contacts()
    assert np.abs(c["pair_force"][:, 0]).sum() == pytest.approx(ms * g, rel=1e-3)


@pytest.mark.parametrize("ice, field", [
    ({"distribution": "quantiles", "d15": 0.2, "d50": 0.135, "d85": 0.185}, "ice.d15"),
    ({"distribution": "quantiles", "d15": -0.05, "d50": 0.135, "d85": 0.185}, "ice.d15"),
    ({"distribution": "quantiles", "d15": 0.075, "d50": 0.135, "d85": 0.1}, "ice.d85"),
    ({"distribution": "quantiles", "d15": 0.075, "d85": 0.185}, "ice.d50"),
    ({"distribution": "lognormal"}, "ice.distribution"),
    ({"d50": 0.1}, "ice.d50"),                                    # not read by uniform floes
    ({"distribution": "crrel_model_ice", "d15": 0.05}, "ice.d15"),  # a preset fixes its quantiles
    ({"distribution": "quantiles", "d15": 0.075, "d50": 0.135, "d85": 0.185, "diameter": 0.1}, "ice.diameter"),
    ({"distribution": "quantiles", "d15": 0.075, "d50": 0.135, "d85": 0.185, "thickness_cv": 2.0},
     "ice.thickness_cv"),
    ({"distribution": "crrel_model_ice", "classes": 0}, "ice.classes"),
    ({"distribution": "crrel_model_ice", "classes": 40, "thickness_classes": 2}, "ice.classes"),
    ({"distribution": "sizes"}, "ice.sizes"),
    ({"distribution": "sizes", "sizes": [[0.1]]}, "ice.sizes"),
    ({"distribution": "sizes", "sizes": [[0.1, 0.2]]}, "ice.sizes"),           # thicker than wide
    ({"distribution": "sizes", "sizes": [[0.1, 0.01], [0.12, 0.01]], "weights": [1.0]}, "ice.weights"),
    ({"distribution": "sizes", "sizes": "big"}, "ice.sizes"),
    ({"distribution": "sizes", "sizes": [[1.0, 0.25]]}, "ice.distribution"),  # floes thicker than the water
])
def test_bad_size_keys_name_the_key(ice, field):
    with pytest.raises(tb.SceneError) as e:
        case_from_dict({"ice": ice, "feed": {"start": "feed"}}, source="x.toml")
    assert e.value.field == field, str(e.value)
    assert str(e.value).startswith(f"x.toml: {field} = ")


def test_the_largest_floe_must_fit_the_prefill_and_the_channel():
    with pytest.raises(tb.SceneError) as e:
        case_from_dict({"ice": {"distribution": "crrel_model_ice"}, "feed": {"start": "prefill"}})
    assert e.value.field == "feed.prefill_spacing" and "0.2154" in str(e.value)
    with pytest.raises(tb.SceneError) as e:
        case_from_dict({"ice": {"distribution": "sizes", "sizes": [[0.5, 0.01]]}, "channel": {"width": 0.6},
                        "feed": {"start": "feed"}})
    assert e.value.field == "channel.width"


def test_a_case_written_out_reads_back_as_the_same_case():
    from ticeboom.flume.scenefile import case_to_dict
    for ice in ({}, {"distribution": "sizes", "sizes": [[0.1, 0.01], [0.12, 0.012]], "weights": [1, 3]},
                {"distribution": "quantiles", "d15": 0.07, "d50": 0.12, "d85": 0.2, "thickness_cv": 0.0}):
        c = case_from_dict({"ice": ice, "feed": {"start": "feed"}})
        d = case_to_dict(c)
        assert case_from_dict(d) == c and d["ice"]["sizes"] == [list(r) for r in c.ice.sizes]


def test_froude_scaling_scales_the_sizes_and_a_presets_sizes():
    from ticeboom.flume.scaling import case_to_toml, scale_case
    c = case_from_dict({"ice": {"distribution": "sizes", "sizes": [[0.1, 0.01], [0.12, 0.012]]},
                        "feed": {"start": "feed"}})
    s = scale_case(c, 25.0)
    assert np.array(s.ice.sizes) == pytest.approx(25 * np.array(c.ice.sizes), rel=1e-15)
    p = case_from_dict({"ice": {"distribution": "crrel_model_ice", "classes": 4}, "feed": {"start": "feed"}})
    ps = scale_case(p, 25.0)                          # the preset's sizes scale with length_scale
    assert floe_sizes(ps.ice, ps.length_scale).d == pytest.approx(25 * floe_sizes(p.ice).d, rel=1e-12)
    assert build_flume(ps)[1].R1 == pytest.approx(25 * build_flume(p)[1].R1, rel=1e-12)
    import tomllib
    assert case_from_dict(tomllib.loads(case_to_toml(s))) == s     # `ticeboom scale` writes the sizes out
