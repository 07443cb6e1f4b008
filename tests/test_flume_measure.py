"""The flume's measurements (ticeboom.flume.measure): the thickness probe against
closed forms and a brute-force cut of its column, the cover's extent and
the boom-line crossings."""
import numpy as np
import pytest

from ticeboom.engine.buoyancy_tables import draft_flat
from ticeboom.model.materials import PAPER_R1, PAPER_R2
from ticeboom.flume.measure import (CoverExtent, area_fraction, boom_crossings, boom_side, cover_extent, cover_report,
                                    profile_points, probe_thickness)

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


def test_cover_extent_finds_the_dense_run_upstream_of_the_head():
    rho = PAPER_R1 + PAPER_R2
    xs = np.arange(2.0, 6.0, 0.14)                       # 13 floes abreast every 0.14 m: dense
    x = np.array([[a, 0.07 + 0.14 * j, 0] for a in xs for j in range(13)])
    stray = np.array([[0.5, 1.0, 0.0]])                  # one floe far upstream is not cover
    e = cover_extent(np.vstack([x, stray]), rho, 1.95)
    assert e.edge_x == pytest.approx(2.0 - rho) and e.head_x == pytest.approx(xs[-1] + rho)
    assert isinstance(e, CoverExtent) and e.length_m == pytest.approx(xs[-1] - 2.0 + 2 * rho)
    assert np.isnan(cover_extent(stray, rho, 1.95).edge_x)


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


def test_cover_report_of_one_and_two_hexagonal_layers():
    """A close-packed hexagonal layer 4.4 m long and 1.2 m wide: its area
    fraction is the hexagonal pi / (2 sqrt 3) = 0.907 (within the partial
    rows at its ends), every floe counts, and the stations every 1.22 m from
    the head read 15 mm within 2 mm (five probes across: one may fall in
    a gap, which reads the rims' few mm less); a second layer shifted into
    the first one's hollows doubles the area fraction and reads 30 mm."""
    rng = np.random.default_rng(3)
    d = 2 * (PAPER_R1 + PAPER_R2)
    zc = draft_flat(PAPER_R1, PAPER_R2)
    one = _hex_layer(10, 32, zc, rng, jitter=0.0)
    one[:, 1] += d / 2
    ext = CoverExtent(one[:, 0].min() - d / 2, one[:, 0].max() + d / 2)
    width = one[:, 1].max() + d / 2
    up = np.tile(UP, (len(one), 1))
    r = cover_report(one, up, PAPER_R1, PAPER_R2, ext, width)
    assert r["floes"] == len(one)
    assert r["area_fraction"] == pytest.approx(np.pi / (2 * np.sqrt(3)), rel=0.06)
    assert len(r["profile_x_m"]) == int(ext.length_m / 1.22) == 3
    assert r["profile_x_m"][0] == pytest.approx(ext.head_x - 0.61)
    assert np.abs(np.array(r["profile_H_m"]) - 0.015).max() < 0.002
    two = np.r_[one, one + [d / 2, d / (2 * np.sqrt(3)), -2 * PAPER_R2]]
    r2 = cover_report(two, np.tile(UP, (len(two), 1)), PAPER_R1, PAPER_R2, ext, width)
    assert r2["area_fraction"] == pytest.approx(2 * r["area_fraction"], rel=0.02)
    assert np.abs(np.array(r2["profile_H_m"]) - 0.030).max() < 0.002


def test_cover_report_without_a_cover_or_too_short_for_a_station():
    none = CoverExtent(float("nan"), float("nan"))
    r = cover_report(np.zeros((0, 3)), np.zeros((0, 3)), PAPER_R1, PAPER_R2, none, 1.95)
    assert r["floes"] == 0 and np.isnan(r["area_fraction"]) and r["profile_x_m"] == [] == r["profile_H_m"]
    xs, pts = profile_points(CoverExtent(1.0, 2.0), 1.95)
    assert len(xs) == 0 and pts.shape == (0, 2)
    x = np.array([[1.5, 0.5, 0.0], [5.0, 0.5, 0.0]])
    assert area_fraction(x, 0.07, CoverExtent(1.0, 2.0), 1.0) == pytest.approx(np.pi * 0.07 ** 2)
