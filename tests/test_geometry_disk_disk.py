"""The fast disk_disk search (closed forms, the arc facing the other disk,
rim_window, Newton, the fixed-point certificate) against the reference
search disk_disk_reference (tests/geometry_reference.py: both rims, false
position)."""
import numpy as np

from geometry_helpers import R2_FLOE, assert_same_squared_distances, disks_intersect, reference_pairs
from geometry_reference import disk_disk_reference


def test_disk_disk_matches_reference(probe):
    # The fast disk_disk (closed forms first, Newton refinement) must find
    # the fixed point of the reference search: squared distance to 1e-12
    # relative (+1e-18 m^2), closest points to 1e-9 m where the minimiser is
    # unique (not for intersecting cores, whose minimisers form a chord, nor
    # for parallel overlapping faces, a whole region); face flag, pc, sn,
    # gap_c identical up to the same tolerance. Both orders of each pair.
    import taichi as ti
    from ticeboom.engine import geometry as geo

    @ti.kernel
    def both(ca: ti.types.ndarray(), na: ti.types.ndarray(), Ra: ti.types.ndarray(),
             cb: ti.types.ndarray(), nb: ti.types.ndarray(), Rb: ti.types.ndarray(),
             out: ti.types.ndarray(), tol: ti.f64):
        for i in range(Ra.shape[0]):
            a = ti.math.vec3(ca[i, 0], ca[i, 1], ca[i, 2])
            an = ti.math.vec3(na[i, 0], na[i, 1], na[i, 2])
            b = ti.math.vec3(cb[i, 0], cb[i, 1], cb[i, 2])
            bn = ti.math.vec3(nb[i, 0], nb[i, 1], nb[i, 2])
            for r in ti.static(range(2)):
                pa, pb, face, pc, sn, gc = geo.disk_disk(a, an, Ra[i], b, bn, Rb[i], tol)
                if ti.static(r == 1):
                    pa, pb, face, pc, sn, gc = disk_disk_reference(a, an, Ra[i], b, bn, Rb[i], tol)
                for k in ti.static(range(3)):
                    out[r, i, k] = pa[k]
                    out[r, i, 3 + k] = pb[k]
                    out[r, i, 6 + k] = pc[k]
                out[r, i, 9] = face
                out[r, i, 10] = sn
                out[r, i, 11] = gc

    rng = np.random.default_rng(20241214)
    m = 1500
    ca, na, Ra, cb, nb, Rb = reference_pairs(rng, m)
    ca, na, Ra, cb, nb, Rb = (np.concatenate([x, y]) for x, y in ((ca, cb), (na, nb), (Ra, Rb),
                                                                     (cb, ca), (nb, na), (Rb, Ra)))
    out = np.zeros((2, len(Ra), 12))
    both(ca, na, Ra, cb, nb, Rb, out, 1e-4)
    new, ref = out
    g_ref = assert_same_squared_distances(new, ref)
    # the families sample touching floes (core distance below 2 R2) and intersecting cores
    fam = np.tile(np.repeat([0, 1, 2], m), 2)
    for f in (0, 1):
        assert np.mean(np.sqrt(g_ref[fam == f]) < 2 * R2_FLOE) > 0.1
    hit = g_ref == 0.0
    tilt = np.linalg.norm(np.cross(na, nb), axis=1) > 1e-9   # the chord test needs the planes to meet
    hit[tilt] |= disks_intersect(ca[tilt], na[tilt], Ra[tilt], cb[tilt], nb[tilt], Rb[tilt])
    flat = (new[:, 9] == 1) & (new[:, 10] < 1e-6)       # parallel overlapping faces: a region is closest
    unique = ~hit & ~flat
    assert unique.sum() > 0.8 * len(Ra) and hit.sum() > 50
    for key, sl in (("pa", slice(0, 3)), ("pb", slice(3, 6)), ("pc", slice(6, 9))):
        dev = np.abs(new[:, sl] - ref[:, sl]).max(1)
        worst = np.flatnonzero(unique & (dev > 1e-9))
        assert worst.size == 0, f"{key}: {worst.size} poses off by up to {dev[worst].max():.3e} m, first {worst[0]}"
    np.testing.assert_array_equal(new[:, 9], ref[:, 9])
    np.testing.assert_array_equal(new[:, 10], ref[:, 10])
    np.testing.assert_allclose(new[unique, 11], ref[unique, 11], rtol=0, atol=1e-9)


def test_rim_window_is_rim_scan(probe):
    # Where rim_window applies (ok = 1) it finds rim_scan's minimum: the same
    # squared distance to 1e-12 relative (+1e-18 m^2) and the same points to
    # 1e-9 m (the root to 1e-13 rad, reached from phi = 0 instead of the
    # false-position point); it applies to most flume rim-rim pairs.
    import taichi as ti
    from ticeboom.engine import geometry as geo

    @ti.kernel
    def both(ca: ti.types.ndarray(), na: ti.types.ndarray(), Ra: ti.types.ndarray(),
             cb: ti.types.ndarray(), nb: ti.types.ndarray(), Rb: ti.types.ndarray(),
             out: ti.types.ndarray()):
        for i in range(Ra.shape[0]):
            a = ti.math.vec3(ca[i, 0], ca[i, 1], ca[i, 2])
            an = ti.math.vec3(na[i, 0], na[i, 1], na[i, 2])
            b = ti.math.vec3(cb[i, 0], cb[i, 1], cb[i, 2])
            bn = ti.math.vec3(nb[i, 0], nb[i, 1], nb[i, 2])
            ok, p, q, g = geo.rim_window(a, an, Ra[i], b, bn, Rb[i])
            p2, q2, g2 = geo.rim_scan(a, an, Ra[i], b, bn, Rb[i], False)
            out[i, 0] = ok
            out[i, 1] = g
            out[i, 2] = g2
            out[i, 3] = ti.max((p - p2).norm(), (q - q2).norm())

    rng = np.random.default_rng(20241215)
    m = 1500
    ca, na, Ra, cb, nb, Rb = reference_pairs(rng, m)
    ca, na, Ra, cb, nb, Rb = (np.concatenate([x, y]) for x, y in ((ca, cb), (na, nb), (Ra, Rb),
                                                                     (cb, ca), (nb, na), (Rb, Ra)))
    out = np.zeros((len(Ra), 4))
    both(ca, na, Ra, cb, nb, Rb, out)
    ok = out[:, 0] == 1
    err = np.abs(out[ok, 1] - out[ok, 2]) - (1e-12 * out[ok, 2] + 1e-18)
    assert np.all(err <= 0.0), f"{np.sum(err > 0)} squared distances differ from rim_scan's"
    unique = ok & (out[:, 2] > 1e-18)            # intersecting cores: a chord of minimisers
    assert np.all(out[unique, 3] <= 1e-9), f"points off by up to {out[unique, 3].max():.2e} m"
    fam = np.tile(np.repeat([0, 1, 2], m), 2)
    assert np.mean(ok[fam == 0]) > 0.5           # rim-rim flume pairs: the window mostly applies


def test_fixed_point_skips_the_second_rim(probe):
    # is_fixed_point(A's rim result) certifies the closest pair of the two
    # disks: wherever it holds, B's own rim search finds no nearer pair
    # (squared distance not below A's by more than rounding, 1e-12 relative
    # + 1e-18 m^2 as in test_disk_disk_matches_reference), and it holds
    # for most rim-rim flume pairs, so disk_disk searches one rim there.
    import taichi as ti
    from ticeboom.engine import geometry as geo

    @ti.kernel
    def sides(ca: ti.types.ndarray(), na: ti.types.ndarray(), Ra: ti.types.ndarray(),
              cb: ti.types.ndarray(), nb: ti.types.ndarray(), Rb: ti.types.ndarray(),
              out: ti.types.ndarray()):
        for i in range(Ra.shape[0]):
            a = ti.math.vec3(ca[i, 0], ca[i, 1], ca[i, 2])
            an = ti.math.vec3(na[i, 0], na[i, 1], na[i, 2])
            b = ti.math.vec3(cb[i, 0], cb[i, 1], cb[i, 2])
            bn = ti.math.vec3(nb[i, 0], nb[i, 1], nb[i, 2])
            va, p, q, g = geo.rim_over_face(a, an, Ra[i], b, bn, Rb[i])
            vb, p2, q2, g2 = geo.rim_over_face(b, bn, Rb[i], a, an, Ra[i])
            out[i, 3] = va + vb
            p, q, g = geo.rim_scan(a, an, Ra[i], b, bn, Rb[i], False)
            p2, q2, g2 = geo.rim_scan(b, bn, Rb[i], a, an, Ra[i], False)
            out[i, 0] = geo.is_fixed_point(p, q, a, an, Ra[i])
            out[i, 1] = g
            out[i, 2] = g2

    rng = np.random.default_rng(20261215)
    m = 1500
    ca, na, Ra, cb, nb, Rb = reference_pairs(rng, m)
    out = np.zeros((len(Ra), 4))
    sides(ca, na, Ra, cb, nb, Rb, out)
    fixed = out[:, 0] == 1
    excess = out[fixed, 1] - out[fixed, 2] - (1e-12 * out[fixed, 1] + 1e-18)   # the tolerance of the reference test
    assert np.all(excess <= 0.0), f"B's rim found a pair nearer than a certified one by {excess.max():.2e} m^2"
    fam = np.repeat([0, 1, 2], m)
    scanned = out[:, 3] == 0                     # pairs for which disk_disk searches rims
    rimrim = scanned & (fam == 0)
    assert np.mean(fixed[rimrim]) > 0.8, np.mean(fixed[rimrim])
    assert np.any(~fixed & scanned)              # and it is not a blanket yes
