"""The CRREL flume scene: scene files, boom, tethers, feed, measurements and
a shortened flume run end to end (issue 4)."""
import json
from pathlib import Path

import h5py
import numpy as np
import pytest

from ticeboom import SceneBuilder, SceneError
from ticeboom.buoyancy_tables import draft_flat
from ticeboom.flume import boom_layout, build_flume
from ticeboom.materials import PAPER_R1, PAPER_R2, add_paper_materials
from ticeboom.measure import CoverExtent, boom_crossings, boom_side, cover_extent, probe_thickness
from ticeboom.paper_data import TABLE4
from ticeboom.run import random_entries, run_case
from ticeboom.scenefile import case_from_dict, load_case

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
    sim.activate(idx[2:5], x[2:5] + [0.5, 0, 0], v=[[0.1, 0, 0]] * 3)
    sim.advance(500)
    sim.deactivate(idx[[0]])
    sim.advance(300)
    assert sim.active().tolist() == [False, True, True, True, True, False]
    assert sim.energy().balance_error < 0.02


RP = 0.015                                                # the probe's radius [m] (30 mm diameter)
UP = np.array([0.0, 0.0, 1.0])


def _hex_layer(rows: int, cols: int, z: float, rng, jitter: float = 5e-4, shift=(0.0, 0.0)) -> np.ndarray:
    """Centres (rows * cols, 3) [m] of a close-packed hexagonal layer of flat
    paper floes (touching, spacing 2 (R1 + R2)) at height z, each jittered
    horizontally by up to `jitter` [m]."""
    d = 2 * (PAPER_R1 + PAPER_R2)
    c = np.array([[i * d + (j % 2) * d / 2, j * d * np.sqrt(3) / 2] for j in range(rows) for i in range(cols)])
    c = c + np.asarray(shift) + rng.uniform(-jitter, jitter, c.shape)
    return np.c_[c, np.full(len(c), z)]


def _rim_reading(dist):
    """A flat floe's thickness [m] under the rod whose axis lies dist [m]
    from its centre: 2 R2 where the footprint covers part of the flat top
    (dist <= R1 + RP), the rounded rim's 2 sqrt(R2^2 - e^2) beyond it, with
    e = dist - R1 - RP."""
    e = np.maximum(np.asarray(dist) - PAPER_R1 - RP, 0.0)
    return 2 * np.sqrt(np.maximum(PAPER_R2 ** 2 - e ** 2, 0.0))


def _column_extent_brute(c, n, p, step=5e-4, iters=60):
    """Vertical extent [m] of one paper floe (centre c, normal n) within the
    rod's column at p, by brute force: vertical lines on a grid over the
    footprint and densely on its boundary circle, each cut by the set of
    points within R2 of the core disk (convex along a line: a ternary
    search for the closest point, bisections for the ends). NaN where no
    line meets the floe."""
    g = np.arange(-RP, RP + step / 2, step)
    gx, gy = np.meshgrid(g, g)
    inside = gx ** 2 + gy ** 2 <= RP ** 2
    t = np.linspace(0, 2 * np.pi, 2000, endpoint=False)
    qx = np.r_[gx[inside], RP * np.cos(t)] + p[0]
    qy = np.r_[gy[inside], RP * np.sin(t)] + p[1]
    n = np.asarray(n, float) / np.linalg.norm(n)

    def dist(z):
        d = np.stack([qx - c[0], qy - c[1], z - c[2]], 1)
        dn = d @ n
        r = np.linalg.norm(d - dn[:, None] * n, axis=1)
        return np.hypot(dn, np.maximum(r - PAPER_R1, 0.0))

    span = PAPER_R1 + PAPER_R2 + 0.01
    a, b = np.full(len(qx), c[2] - span), np.full(len(qx), c[2] + span)
    for _ in range(iters):
        m1, m2 = a + (b - a) / 3, b - (b - a) / 3
        left = dist(m1) < dist(m2)
        a, b = np.where(left, a, m1), np.where(left, m2, b)
    zmin = 0.5 * (a + b)
    hit = dist(zmin) <= PAPER_R2
    if not hit.any():
        return float("nan")
    top_lo, top_hi = zmin.copy(), np.full(len(qx), c[2] + span)
    bot_lo, bot_hi = np.full(len(qx), c[2] - span), zmin.copy()
    for _ in range(iters):
        mt, mb = 0.5 * (top_lo + top_hi), 0.5 * (bot_lo + bot_hi)
        it, ib = dist(mt) <= PAPER_R2, dist(mb) <= PAPER_R2
        top_lo, top_hi = np.where(it, mt, top_lo), np.where(it, top_hi, mt)
        bot_lo, bot_hi = np.where(ib, bot_lo, mb), np.where(ib, mb, bot_hi)
    return float(top_lo[hit].max() - bot_hi[hit].min())


def _tilted(theta, azimuth=0.0):
    """A unit normal tilted theta [rad] from the vertical towards azimuth [rad]."""
    return np.array([np.sin(theta) * np.cos(azimuth), np.sin(theta) * np.sin(azimuth), np.cos(theta)])


def test_probe_reads_a_flat_floe_as_15_mm_wherever_the_rod_covers_its_flat_top():
    """The flat-ended rod stops on the flat top and the flat bottom as long
    as its footprint overlaps the core disk: at the centre and out to
    R1 + RP = 77.5 mm, past the floe's own rim at 70 mm. Open water: NaN."""
    zc = draft_flat(PAPER_R1, PAPER_R2)
    r = np.array([0.0, 0.03, 0.06, 0.07, 0.075, 0.077, 0.0774])
    az = np.linspace(0, 2 * np.pi, len(r), endpoint=False)
    pts = np.c_[r * np.cos(az), r * np.sin(az)]
    floe = np.array([[0, 0, zc]])
    h = probe_thickness(floe, UP[None], PAPER_R1, PAPER_R2, pts, RP)
    assert np.abs(h - 2 * PAPER_R2).max() < 1e-4
    assert np.isnan(probe_thickness(floe, UP[None], PAPER_R1, PAPER_R2, np.array([[0.5, 0.5]]), RP)[0])
    assert np.isnan(probe_thickness(np.zeros((0, 3)), np.zeros((0, 3)), PAPER_R1, PAPER_R2, pts, RP)).all()


def test_probe_reads_a_flat_hexagonal_single_layer_as_15_mm():
    """A close-packed (jittered) hexagonal layer of flat floes at one height,
    probed at 2,000 random points: each point reads what its nearest floe
    gives alone (_rim_reading, within 0.01 mm); every point whose footprint
    meets a flat top (within R1 + RP of a centre) reads 15 mm within
    0.1 mm; the few points in the gaps between three floes, where the
    footprint reaches only rims, read a little less (never below 13 mm);
    and the mean over all points is 15 mm within 0.1 mm."""
    rng = np.random.default_rng(2)
    x = _hex_layer(12, 12, draft_flat(PAPER_R1, PAPER_R2), rng)
    pts = np.c_[rng.uniform(0.3, 1.4, 2000), rng.uniform(0.3, 1.2, 2000)]
    h = probe_thickness(x, np.tile(UP, (len(x), 1)), PAPER_R1, PAPER_R2, pts, RP)
    assert np.isfinite(h).all()
    nearest = np.hypot(pts[:, None, 0] - x[None, :, 0], pts[:, None, 1] - x[None, :, 1]).min(axis=1)
    assert np.abs(h - _rim_reading(nearest)).max() < 1e-5
    on_top = nearest <= PAPER_R1 + RP
    assert on_top.mean() > 0.9 and np.abs(h[on_top] - 2 * PAPER_R2).max() < 1e-4
    assert h.min() > 0.013
    assert abs(h.mean() - 2 * PAPER_R2) < 1e-4


def test_probe_reads_two_stacked_layers_as_30_mm():
    """Two floes stacked face to face read 4 R2 = 30 mm; so do two stacked
    hexagonal layers (the lower one in the upper one's hollows) at every
    point whose footprint meets a flat top in both layers, and on average
    over 2,000 random points, each within 0.1 mm."""
    zc = draft_flat(PAPER_R1, PAPER_R2)
    two = np.array([[0, 0, zc], [0.01, -0.005, zc - 2 * PAPER_R2]])
    pts = np.array([[0.0, 0.0], [0.04, 0.01], [-0.05, 0.03]])
    h = probe_thickness(two, np.tile(UP, (2, 1)), PAPER_R1, PAPER_R2, pts, RP)
    assert np.abs(h - 4 * PAPER_R2).max() < 1e-4
    rng = np.random.default_rng(3)
    d = 2 * (PAPER_R1 + PAPER_R2)
    upper = _hex_layer(12, 12, zc, rng)
    lower = _hex_layer(12, 12, zc - 2 * PAPER_R2, rng, shift=(d / 2, d / (2 * np.sqrt(3))))
    x = np.r_[upper, lower]
    pts = np.c_[rng.uniform(0.3, 1.4, 2000), rng.uniform(0.3, 1.2, 2000)]
    h = probe_thickness(x, np.tile(UP, (len(x), 1)), PAPER_R1, PAPER_R2, pts, RP)
    assert np.isfinite(h).all()

    def near(layer):
        return np.hypot(pts[:, None, 0] - layer[None, :, 0], pts[:, None, 1] - layer[None, :, 1]).min(axis=1)

    both = (near(upper) <= PAPER_R1 + RP) & (near(lower) <= PAPER_R1 + RP)
    assert both.mean() > 0.8 and np.abs(h[both] - 4 * PAPER_R2).max() < 1e-4
    assert abs(h.mean() - 4 * PAPER_R2) < 1e-4


@pytest.mark.parametrize("theta, azimuth, p", [
    (0.2, 0.0, (0.0, 0.0)),                  # a gentle tilt over the flat faces
    (0.2, 2.0, (0.03, -0.02)),
    (1.0, 0.5, (0.02, 0.03)),                # steep
    (0.6, 1.0, (0.06, 0.02)),                # over the rim
    (np.pi / 2, 0.3, (0.0, 0.0)),            # edge-on: the rod stands on the rim
    (np.pi / 2, 0.0, (0.004, 0.04)),
    (np.pi - 0.4, 0.7, (-0.02, 0.01)),       # an upside-down normal
])
def test_probe_reads_a_tilted_floe_as_its_vertical_extent_under_the_rod(theta, azimuth, p):
    """A tilted floe reads the vertical extent of the floe within the rod's
    column, as a brute-force cut of the column by vertical lines finds it
    (_column_extent_brute), within 0.1 mm; over the flat faces that is
    2 R2 / cos(theta) + 2 RP tan(theta)."""
    c = np.array([0.0, 0.0, 0.01])
    n = _tilted(theta, azimuth)
    h = probe_thickness(c[None], n[None], PAPER_R1, PAPER_R2, np.array([p]), RP)[0]
    assert h == pytest.approx(_column_extent_brute(c, n, p), abs=1e-4)
    if theta == 0.2:
        assert h == pytest.approx(2 * PAPER_R2 / np.cos(0.2) + 2 * RP * np.tan(0.2), abs=1e-4)


def test_probe_grazing_a_rim_reads_a_small_non_negative_thickness_and_nan_beyond_reach():
    """A flat floe probed 75-84.9 mm from its centre: the footprint reaches
    the flat top out to 77.5 mm (15 mm), then only the rounded rim, which
    reads 2 sqrt(R2^2 - e^2), e = dist - 77.5 mm, small but positive close
    to R1 + R2 + RP = 85 mm; no ice lies under the rod beyond it: NaN."""
    zc = draft_flat(PAPER_R1, PAPER_R2)
    r = np.array([0.075, 0.0775, 0.078, 0.08, 0.082, 0.084, 0.0845, 0.0849, 0.08499])
    h = probe_thickness(np.array([[0, 0, zc]]), UP[None], PAPER_R1, PAPER_R2, np.c_[r, 0.0 * r], RP)
    assert np.abs(h - _rim_reading(r)).max() < 1e-4
    assert (h >= 0).all() and h[-1] < 1e-3
    far = np.array([0.0851, 0.09, 0.2])
    assert np.isnan(probe_thickness(np.array([[0, 0, zc]]), UP[None], PAPER_R1, PAPER_R2,
                                    np.c_[0.0 * far, far], RP)).all()


def test_probe_is_never_negative_over_random_tilted_floes():
    """3,000 random poses (normals uniform over the sphere, so edge-on and
    upside-down ones too) probed at random points out to beyond the reach
    R1 + R2 + RP, one floe to a point: every reading is NaN or >= 0; NaN
    beyond the reach, finite wherever the rod's axis passes over the core
    disk; n and -n read the same; and random piles of a few tilted floes
    read >= 0, no less than any one of their floes alone. Seeded."""
    rng = np.random.default_rng(11)
    k = 3000
    n = rng.normal(size=(k, 3))
    n /= np.linalg.norm(n, axis=1)[:, None]
    c = np.c_[np.arange(k) * 1.0, np.zeros(k), rng.uniform(-0.05, 0.05, k)]
    r, az = rng.uniform(0, 0.09, k), rng.uniform(0, 2 * np.pi, k)
    pts = np.c_[c[:, 0] + r * np.cos(az), r * np.sin(az)]
    h = probe_thickness(c, n, PAPER_R1, PAPER_R2, pts, RP)
    assert np.all(np.isnan(h) | (h >= 0))
    assert np.isnan(h[r >= PAPER_R1 + PAPER_R2 + RP]).all()
    d = np.c_[pts - c[:, :2], np.zeros(k)]                 # the axis over the core disk: solve for the disk point
    over = np.abs(n[:, 2]) > 1e-3
    t = -np.sum(d * n, 1) / np.where(over, n[:, 2], 1.0)   # the axis meets the disk's plane at height t
    s = d + t[:, None] * UP
    assert np.isfinite(h[over & (np.linalg.norm(s, axis=1) <= PAPER_R1)]).all()
    assert np.allclose(h, probe_thickness(c, -n, PAPER_R1, PAPER_R2, pts, RP), atol=1e-6, equal_nan=True)
    piles, four = 20, 4                                    # piles of four floes about points 1 m apart
    m = rng.normal(size=(piles * four, 3))
    m /= np.linalg.norm(m, axis=1)[:, None]
    p = np.c_[np.repeat(np.arange(piles) * 1.0, four), np.zeros(piles * four)]
    x = np.c_[p + rng.uniform(-0.08, 0.08, (piles * four, 2)), rng.uniform(-0.04, 0.04, piles * four)]
    pile = probe_thickness(x, m, PAPER_R1, PAPER_R2, p[::four], RP)
    apart = np.c_[np.zeros(piles * four), 10.0 * (np.arange(piles * four) % four)]   # each floe alone, 10 m apart
    alone = probe_thickness(x + np.c_[apart, np.zeros(piles * four)], m, PAPER_R1, PAPER_R2, p + apart,
                            RP).reshape(piles, four)
    assert np.isfinite(alone).any()
    for j in range(piles):
        if np.isfinite(alone[j]).any():
            assert pile[j] >= np.nanmax(alone[j]) - 1e-9 and np.nanmax(alone[j]) >= 0
        else:
            assert np.isnan(pile[j])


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


def test_cover_extent_finds_the_dense_run_upstream_of_the_head():
    rho = PAPER_R1 + PAPER_R2
    xs = np.arange(2.0, 6.0, 0.14)                       # 13 floes abreast every 0.14 m: dense
    x = np.array([[a, 0.07 + 0.14 * j, 0] for a in xs for j in range(13)])
    stray = np.array([[0.5, 1.0, 0.0]])                  # one floe far upstream is not cover
    e = cover_extent(np.vstack([x, stray]), rho, 1.95)
    assert e.edge_x == pytest.approx(2.0 - rho) and e.head_x == pytest.approx(xs[-1] + rho)
    assert isinstance(e, CoverExtent) and e.length_m == pytest.approx(xs[-1] - 2.0 + 2 * rho)
    assert np.isnan(cover_extent(stray, rho, 1.95).edge_x)


def short_flume(walls: str) -> dict:
    """A 6 m flume, 0.8 m wide, with a 3.2 m cover (four channel widths, so
    that rough walls can take most of the load): about 120 floes, 3 logs."""
    return {"name": f"short_{walls}", "seed": 3,
            "channel": {"length": 6.0, "width": 0.8, "boom_x": 5.0, "barrier_upstream": 1.0,
                        "cover_upstream": 4.2, "walls": walls, "depth": 0.173},
            "water": {"cd1": 0.03, "vw1": 0.14, "cd2": 0.05, "vw2": 0.15},
            "ice": {"max_floes": 400},
            "boom": {"segments": 3, "sag": 0.24},
            "feed": {"start": "prefill"},
            "run": {"phase1_max": 15.0, "phase2_max": 45.0, "rest_speed": 0.003, "rest_hold": 2.0,
                    "average": 2.0, "settle": 0.5},
            "numerics": {"skin": 0.008},
            "output": {"snapshot_interval": 5.0, "probes": 300}}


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


def test_boom_crossings_under_and_over():
    """The boom line runs through the log centres and the wall anchors; a
    floe that crosses it is under when its centre is below the logs' axis."""
    logs = np.array([[5.3, 1.5, 0.002], [5.4, 1.0, -0.001], [5.3, 0.5, 0.0]])      # an arc, unsorted in y
    before = np.array([[5.25, 1.0, -0.006], [5.25, 1.0, -0.006], [5.02, 0.1, -0.04], [5.35, 1.5, -0.006]])
    after = np.array([[5.45, 1.0, -0.030], [5.45, 1.0, 0.010], [5.10, 0.1, -0.04], [5.36, 1.5, -0.006]])
    s0, _ = boom_side(before, logs, 2.0, 5.0)
    s1, z_axis = boom_side(after, logs, 2.0, 5.0)
    assert s0.tolist() == [-1, -1, -1, 1]
    # floe 2 near the wall: the line there runs from the anchor (5.0, 0) to the log at y = 0.5 (x = 5.06 at y = 0.1)
    assert s1.tolist() == [1, 1, 1, 1]
    assert np.allclose(z_axis[:2], -0.001) and np.isclose(z_axis[2], 0.0)
    under, over = boom_crossings(s0, s1, after[:, 2], z_axis)
    assert under.tolist() == [True, False, True, False]          # floe 3 was already downstream
    assert over.tolist() == [False, True, False, False]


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
    assert (d_rough / "forces.png").stat().st_size > 10_000
    from ticeboom.render_meshes import offscreen_unavailable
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


def test_build_flume_counts_walls_and_cylinders():
    c = case_from_dict(short_flume("rough"))
    sb, lay = build_flume(c)
    n_cyl = sum(1 for w in lay.wall_names if w.startswith("cyl_"))
    assert n_cyl > 2 * int(6.0 / 0.21) - 12 and lay.prefilled > 80
    sb2, lay2 = build_flume(case_from_dict(short_flume("smooth")))
    assert lay2.wall_names == ["wall_left", "wall_right"]


def test_scene_file_edge_rule_reaches_the_contact_law():
    from ticeboom import EdgeRule
    d = short_flume("smooth")
    assert build_flume(case_from_dict(d))[0].contact.edge_rule == EdgeRule.BOTH        # the code default
    d["friction"] = {"edge_rule": "either"}
    assert build_flume(case_from_dict(d))[0].contact.edge_rule == EdgeRule.EITHER


def test_section_force_counts_only_contacts_that_cross_the_section():
    from ticeboom.jamtheory import section_force
    x = np.array([[0.0, 0, 0], [0.1, 0, 0], [0.2, 0, 0]])
    pi, pj = np.array([0, 1]), np.array([1, 2])
    pf = np.array([[-2.0, 0.3, 0], [-5.0, 0, 0]])     # force on i from j: pushing i upstream (compression)
    assert section_force(x, pi, pj, pf, 0.05) == pytest.approx(2.0)
    assert section_force(x, pi, pj, pf, 0.15) == pytest.approx(5.0)
    assert section_force(x, pi, pj, pf, 0.5) == 0.0
    assert section_force(x, pj, pi, -pf, 0.15) == pytest.approx(5.0)   # either owner order


def test_eq7_limits():
    from ticeboom.jamtheory import eq7
    mu1 = 0.375
    assert eq7(np.log(10) / (2 * mu1), mu1) == pytest.approx(0.9 / (2 * mu1))
    assert eq7(1e3, mu1) == pytest.approx(1 / (2 * mu1)) and eq7(0.0, mu1) == 0.0


@pytest.mark.slow
@pytest.mark.xdist_group("short_flumes")   # one worker computes the three flumes once
def test_jam_theory_of_the_short_rough_flume(short_runs, tmp_path):
    from ticeboom.jamtheory import analyze_run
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
    from ticeboom.jamtheory import equilibrium_snapshot, section_force
    snap = equilibrium_snapshot(d)
    for k in (len(j.fig8_x_star) // 2, 3 * len(j.fig8_x_star) // 4):
        xs = j.edge_x_m + j.fig8_x_star[k] * j.width_m
        through = section_force(snap["x"], snap["pair_i"], snap["pair_j"], snap["pair_force"], xs)
        integral = j.fig8_f_star[k] * j.tau_Pa * j.width_m ** 2
        assert through == pytest.approx(integral, abs=0.1 * (s["boom_force_N"] + s["wall_force_N"]))
    assert (tmp_path / "fig8.png").stat().st_size > 10_000 and (tmp_path / "jam_theory.json").is_file()


def test_an_interrupted_run_still_writes_its_outputs(tmp_path, monkeypatch):
    from ticeboom import run as run_mod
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
    """Issue 5: with frictionless plane walls nothing but the boom can hold
    the cover, so the force through it grows linearly, f* = x*."""
    from ticeboom.jamtheory import analyze_run, equilibrium_snapshot, section_force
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


def test_table4_start_column_names_each_seed_when_they_differ(tmp_path):
    # The "start" column of Table 4 comes from the runs' own parameters: one
    # word when all seeds agree, each seed's start when they do not.
    import json

    import h5py
    from ticeboom.table4 import _start_of
    for seed, start in ((1, "prefill"), (2, "feed")):
        d = tmp_path / "case" / f"seed{seed}"
        d.mkdir(parents=True)
        with h5py.File(d / "run.h5", "w") as f:
            f.attrs["case_json"] = json.dumps({"feed": {"start": start}})
    assert _start_of(tmp_path / "case", "feed") == "seed1 prefill, seed2 feed"
    (tmp_path / "case" / "seed2" / "run.h5").unlink()
    assert _start_of(tmp_path / "case", "feed") == "prefill"
    assert _start_of(tmp_path / "none", "feed") == "feed"


def _fake_run(d, toml_text, case):
    import json

    import h5py
    from ticeboom.scenefile import case_to_dict
    d.mkdir(parents=True)
    with h5py.File(d / "run.h5", "w") as f:
        f.attrs["case_json"] = json.dumps(case_to_dict(case))
        f.attrs["scene_toml"] = toml_text


def test_physics_changes_name_what_a_run_set_on_its_scene_file(tmp_path):
    # Table 4 and 5 rows say which physical parameters a run changed with
    # --set (seeds, numerics and outputs are not physics).
    import dataclasses
    import tomllib

    from ticeboom.table4 import physics_changes
    text = (Path(__file__).parents[1] / "scenes" / "crrel_smooth_q053.toml").read_text()
    case = case_from_dict(tomllib.loads(text))
    _fake_run(tmp_path / "same", text, dataclasses.replace(
        case, seed=2, numerics=dataclasses.replace(case.numerics, max_neighbours=64)))
    assert physics_changes(tmp_path / "same") == ""
    other_rule = "both" if case.friction.edge_rule == "either" else "either"
    _fake_run(tmp_path / "heavy", text, dataclasses.replace(
        case, boom=dataclasses.replace(case.boom, density=900.0),
        friction=dataclasses.replace(case.friction, edge_rule=other_rule)))
    assert physics_changes(tmp_path / "heavy") == f"friction.edge_rule={other_rule} boom.density=900"
    # a table made after the scene file changed labels the run by what it
    # differs in from the file as it is now
    now = tmp_path / "crrel_smooth_q053.toml"
    assert "[boom]" not in text                       # the boom at its default density
    now.write_text(text + "\n[boom]\ndensity = 900.0\n")
    assert physics_changes(tmp_path / "heavy", now) == f"friction.edge_rule={other_rule}"
    assert physics_changes(tmp_path / "same", now) == "boom.density=800"
    assert physics_changes(tmp_path / "same", tmp_path / "missing.toml") == ""


def test_table5_lists_failed_runs_of_every_runs_folder_with_their_changes(tmp_path, capsys):
    import argparse
    import dataclasses
    import json
    import tomllib

    from ticeboom.jamtheory import table5_main
    text = (Path(__file__).parents[1] / "scenes" / "crrel_smooth_q053.toml").read_text()
    case = case_from_dict(tomllib.loads(text))
    for root, rho in (("a", case.boom.density), ("b", 900.0)):         # the scene file's density, then another
        d = tmp_path / root / "crrel_smooth_q053" / "seed2"
        _fake_run(d, text, dataclasses.replace(case, boom=dataclasses.replace(case.boom, density=rho)))
        (d / "summary.json").write_text(json.dumps({"boom_held": False, "stop_reason": "boom failed", "seed": 2}))
    rc = table5_main(argparse.Namespace(runs=[str(tmp_path / "a"), str(tmp_path / "b")], out=str(tmp_path / "out")))
    md = (tmp_path / "out" / "table5.md").read_text()
    assert rc == 0 and "crrel_smooth_q053 seed 2, crrel_smooth_q053 seed 2 (boom.density=900)." in md
    assert "| changed |" in md and (tmp_path / "out" / "table5.csv").read_text().startswith(
        "discharge,walls,source,seed,changed,K1")
