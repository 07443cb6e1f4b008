"""The narrow phase (ticeboom.engine.geometry through GeometryProbe) on
random poses against the certified brute-force reference
(tests/geometry_helpers.py), and its swap symmetry and translation
invariance."""
import numpy as np
import pytest

from geometry_helpers import (R_FLOE, SHAPES, TOL_D, TOL_ON, check_on_cores, compare, disks_intersect, grid_zoom,
                              rand_unit, random_pairs, run, seg_crosses_disk, unit)


# ----------------------------------------------------------------------------
# random poses against the certified reference
# ----------------------------------------------------------------------------
def test_random_disk_disk_separated(probe):
    # d_ref = min_{x in disk A} |x - P_B(x)| (grid + zoom + alternating
    # projections, certified by the support-function bound); 150 poses,
    # the intersecting ones (closed-form chord test) only checked for the
    # closest points lying on the cores here.
    rng = np.random.default_rng(20240601)
    ca, na, Ra, cb, nb, Rb = random_pairs(rng, 150, "disk", "disk")
    hit = disks_intersect(ca, na, Ra, cb, nb, Rb)
    assert 20 < hit.sum() < 130  # both regimes are sampled
    sep = ~hit
    compare(probe, "disk-disk", ca[sep], na[sep], Ra[sep], cb[sep], nb[sep], Rb[sep])
    res = run(probe, "disk-disk", ca[hit], na[hit], Ra[hit], cb[hit], nb[hit], Rb[hit])
    check_on_cores(res, "disk", ca[hit], na[hit], Ra[hit], "disk", cb[hit], nb[hit], Rb[hit])


def test_random_disk_disk_intersecting(probe):
    # Cores intersect (chords of both disks on the line where their planes
    # meet overlap) => the true distance is 0: dist < 1e-9 required.
    rng = np.random.default_rng(20240601)
    ca, na, Ra, cb, nb, Rb = random_pairs(rng, 150, "disk", "disk")
    hit = disks_intersect(ca, na, Ra, cb, nb, Rb)
    res = run(probe, "disk-disk", ca[hit], na[hit], Ra[hit], cb[hit], nb[hit], Rb[hit])
    d = res["dist"]
    assert np.all(d < TOL_D), f"{np.sum(d >= TOL_D)} of {hit.sum()} intersecting pairs report dist up to {d.max():.3e}"


def test_intersecting_disks_pinned_pose(probe):
    # Closed-form chord test says the cores intersect; brute force gives 0.
    ca, na = np.zeros((1, 3)), np.array([[0, 0, 1.0]])
    cb = np.array([[0.018, 0.029, -0.01]])
    nb = np.array([[np.sin(0.36) * np.cos(5.17), np.sin(0.36) * np.sin(5.17), np.cos(0.36)]])
    assert disks_intersect(ca, na, np.array([R_FLOE]), cb, nb, np.array([0.03]))[0]
    res = run(probe, "disk-disk", ca, na, R_FLOE, cb, nb, 0.03)
    assert res["dist"][0] < TOL_D, f"dist {res['dist'][0]:.3e} for intersecting cores"


def test_random_disk_segment(probe):
    # d_ref = min_{x in disk A} |x - P_seg(x)| (P_seg: clamp the axial
    # coordinate), certified; segments piercing the disk must give dist < 1e-9.
    rng = np.random.default_rng(20240602)
    ca, na, Ra, cb, nb, Rb = random_pairs(rng, 100, "disk", "seg")
    hit = seg_crosses_disk(ca, na, Ra, cb, nb, Rb)
    assert 5 < hit.sum() < 90
    compare(probe, "disk-segment", ca, na, Ra, cb, nb, Rb, intersect=hit)


def test_random_segment_disk(probe):
    # d_ref = min_{x on segment A} |x - P_disk(x)| (1-D grid + zoom), certified.
    rng = np.random.default_rng(20240603)
    ca, na, Ra, cb, nb, Rb = random_pairs(rng, 100, "seg", "disk")
    hit = seg_crosses_disk(cb, nb, Rb, ca, na, Ra)
    compare(probe, "segment-disk", ca, na, Ra, cb, nb, Rb, intersect=hit)


def test_random_segment_segment(probe):
    # d_ref = min_{x on segment A} |x - P_segB(x)|, certified.
    rng = np.random.default_rng(20240604)
    ca, na, Ra, cb, nb, Rb = random_pairs(rng, 100, "seg", "seg")
    compare(probe, "segment-segment", ca, na, Ra, cb, nb, Rb)


def _plane_reference(ca, na, Ra, p0, m):
    """Brute force: h_min = min_{x in disk} (x - p0).m by grid + zoom."""
    x, _, _ = grid_zoom("disk", ca, na, Ra, lambda X: np.sum((X - p0[:, None]) * m[:, None], axis=-1))
    return np.sum((x - p0) * m, axis=1)


def test_random_disk_plane(probe):
    # Reference: h_min = min over the disk of the signed height (x - p0).m
    # (brute force), dist_ref = |h_min|; pa = ca - Ra t/|t|, t = m - (m.na) na
    # (documented lowest point); pb = pa - ((pa - p0).m) m (foot).
    rng = np.random.default_rng(20240605)
    k = 100
    ca = rng.uniform(-0.05, 0.05, (k, 3))
    na = rand_unit(rng, k)
    Ra = np.where(np.arange(k) % 2 == 0, R_FLOE, rng.uniform(0.02, R_FLOE, k))
    p0 = ca + rand_unit(rng, k) * rng.uniform(0.0, 0.15, (k, 1))
    m = rand_unit(rng, k)
    res = run(probe, "disk-plane", ca, na, Ra, p0, m)
    h = _plane_reference(ca, na, Ra, p0, m)
    assert np.sum(h < 0) > 10 and np.sum(h > 0) > 10  # crossing and clear planes sampled
    err = np.abs(res["dist"] - np.abs(h))
    assert err.max() < TOL_D, f"worst {err.max():.3e} at {np.argmax(err)}"
    t = m - np.sum(m * na, 1, keepdims=True) * na
    pa = ca - Ra[:, None] * unit(t)
    assert np.abs(res["pa"] - pa).max() < TOL_ON
    check_on_cores(res, "disk", ca, na, Ra, "plane", p0, m, None)
    # pa - pb along the plane normal, signed height of pa is the brute-force minimum
    assert np.linalg.norm(np.cross(res["pa"] - res["pb"], m), axis=1).max() < TOL_ON
    assert np.abs(np.sum((res["pa"] - p0) * m, 1) - h).max() < 1e-12
    assert np.all(res["edge_a"] == 1) and np.all(res["face"] == 0)


def test_disk_plane_nearly_flat(probe):
    # Disk tilted by alpha from the plane: face = 1 iff sin(alpha) < tol; the
    # face contact acts at the centre pc = ca; dist = |h_c - Ra sin(alpha)|.
    # (t = m - (m.na) na cancels for tiny alpha: up to Ra alpha ~ 6e-10 m off,
    # inside TOL_D.)
    alphas = np.array([0.0, 1e-12, 1e-10, 1e-8, 1e-7, 1e-5, 9e-5, 2e-4, 1e-3, 0.1])
    k = len(alphas)
    na = np.stack([np.sin(alphas), np.zeros(k), np.cos(alphas)], 1)
    ca = np.tile([0.01, -0.02, 0.03], (k, 1))
    p0 = np.tile([0.3, 0.2, 0.0], (k, 1))
    m = np.tile([0.0, 0.0, 1.0], (k, 1))
    res = run(probe, "disk-plane", ca, na, R_FLOE, p0, m)
    np.testing.assert_allclose(res["dist"], 0.03 - R_FLOE * np.sin(alphas), rtol=0, atol=TOL_D)
    np.testing.assert_array_equal(res["face"], (np.sin(alphas) < 1e-4).astype(int))
    np.testing.assert_allclose(res["pc"], ca, rtol=0, atol=1e-15)


# ----------------------------------------------------------------------------
# symmetry
# ----------------------------------------------------------------------------
def test_swap_symmetry(probe):
    # d(A, B) = d(B, A); for separated pairs the closest points swap.
    rng = np.random.default_rng(20240617)
    ca, na, Ra, cb, nb, Rb = random_pairs(rng, 150, "disk", "disk")
    r1 = run(probe, "disk-disk", ca, na, Ra, cb, nb, Rb)
    r2 = run(probe, "disk-disk", cb, nb, Rb, ca, na, Ra)
    np.testing.assert_allclose(r1["dist"], r2["dist"], rtol=0, atol=1e-13)
    sep = ~disks_intersect(ca, na, Ra, cb, nb, Rb)
    np.testing.assert_allclose(r1["pa"][sep], r2["pb"][sep], rtol=0, atol=1e-10)
    np.testing.assert_allclose(r1["pb"][sep], r2["pa"][sep], rtol=0, atol=1e-10)
    ca, na, Ra, cb, nb, Rb = random_pairs(rng, 150, "disk", "seg")
    r1 = run(probe, "disk-segment", ca, na, Ra, cb, nb, Rb)
    r2 = run(probe, "segment-disk", cb, nb, Rb, ca, na, Ra)
    np.testing.assert_allclose(r1["dist"], r2["dist"], rtol=0, atol=1e-13)
    np.testing.assert_allclose(r1["pa"], r2["pb"], rtol=0, atol=1e-12)
    np.testing.assert_allclose(r1["pb"], r2["pa"], rtol=0, atol=1e-12)
    ca, na, Ra, cb, nb, Rb = random_pairs(rng, 150, "seg", "seg")
    r1 = run(probe, "segment-segment", ca, na, Ra, cb, nb, Rb)
    r2 = run(probe, "segment-segment", cb, nb, Rb, ca, na, Ra)
    np.testing.assert_allclose(r1["dist"], r2["dist"], rtol=0, atol=1e-13)


# ----------------------------------------------------------------------------
# translation invariance
# ----------------------------------------------------------------------------
@pytest.mark.parametrize("kind", ["disk-disk", "disk-segment", "segment-disk", "segment-segment", "disk-plane"])
def test_translation_invariance(probe, kind):
    # Shifting both bodies by s (|s_i| <= 2 m) shifts pa, pb, pc by s and
    # leaves dist and the flags unchanged (to 1e-12).
    rng = np.random.default_rng(20240618)
    shA, shB = SHAPES.get(kind, ("disk", "disk"))
    ca, na, Ra, cb, nb, Rb = random_pairs(rng, 150, shA, shB)
    s = rng.uniform(-2, 2, 3)
    r1 = run(probe, kind, ca, na, Ra, cb, nb, Rb)
    r2 = run(probe, kind, ca + s, na, Ra, cb + s, nb, Rb)
    # intersecting disks have a whole chord of closest points: positions only
    # for separated pairs there
    ok = ~disks_intersect(ca, na, Ra, cb, nb, Rb) if kind == "disk-disk" else np.ones(len(ca), bool)
    for key in ("pa", "pb", "pc"):
        np.testing.assert_allclose(r2[key][ok] - s, r1[key][ok], rtol=0, atol=1e-12, err_msg=key)
    np.testing.assert_allclose(r2["dist"], r1["dist"], rtol=0, atol=1e-12)
    for key in ("edge_a", "edge_b", "face"):
        np.testing.assert_array_equal(r2[key][ok], r1[key][ok], err_msg=key)
