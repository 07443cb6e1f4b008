"""disk_disk_warm (ticeboom.engine.geometry.warm) from warm starts
against the reference search disk_disk_reference
(tests/geometry_reference.py): the same minimum, the warm start it hands
on, the warm bracket and the flat-start probe at lens corners."""
import numpy as np
import pytest

from geometry_helpers import R2_FLOE, R_FLOE, assert_same_squared_distances, reference_pairs, tilted_normals
from geometry_reference import disk_disk_reference


@pytest.mark.parametrize("start", ["own", "near", "random"])
def test_warm_started_disk_disk_matches_reference(probe, start):
    # disk_disk_warm from a warm start (the reference's own rim angle of A's
    # closest point, that angle +-0.1 rad, or a random angle) finds the
    # reference's minimum like disk_disk: the warm result is kept only where
    # the fixed-point certificate proves it the closest pair. And the warm
    # start it hands on is the angle of A's closest point on its rim.
    import taichi as ti
    from ticeboom.engine import geometry as geo

    @ti.kernel
    def run(ca: ti.types.ndarray(), na: ti.types.ndarray(), Ra: ti.types.ndarray(),
            cb: ti.types.ndarray(), nb: ti.types.ndarray(), Rb: ti.types.ndarray(),
            warm: ti.types.ndarray(), out: ti.types.ndarray(), tol: ti.f64):
        for i in range(Ra.shape[0]):
            a = ti.math.vec3(ca[i, 0], ca[i, 1], ca[i, 2])
            an = ti.math.vec3(na[i, 0], na[i, 1], na[i, 2])
            b = ti.math.vec3(cb[i, 0], cb[i, 1], cb[i, 2])
            bn = ti.math.vec3(nb[i, 0], nb[i, 1], nb[i, 2])
            w0 = ti.math.vec2(warm[i, 0], warm[i, 1])
            pa, pb, face, pc, sn, gc, w = geo.disk_disk_warm(a, an, Ra[i], b, bn, Rb[i], tol, w0)
            rpa, rpb, rf, rpc, rsn, rgc = disk_disk_reference(a, an, Ra[i], b, bn, Rb[i], tol)
            for k in ti.static(range(3)):
                out[0, i, k] = pa[k]
                out[0, i, 3 + k] = pb[k]
                out[1, i, k] = rpa[k]
                out[1, i, 3 + k] = rpb[k]
            rw = geo.rim_direction(rpa, a, an)
            out[0, i, 6], out[0, i, 8] = w[0], w[1]
            out[1, i, 6], out[1, i, 8] = rw[0], rw[1]
            out[1, i, 7] = geo.on_rim(rpa, a, Ra[i])
            va, p1, q1, g1 = geo.rim_over_face(a, an, Ra[i], b, bn, Rb[i])
            vb, p2, q2, g2 = geo.rim_over_face(b, bn, Rb[i], a, an, Ra[i])
            ok = 0
            if geo.has_warm(w0):
                ok, p3, q3, g3, w3 = geo.rim_warm(a, an, Ra[i], b, bn, Rb[i], w0)
                ok4, p4, q4, g4, w4, flat = geo.rim_warm_flat(a, an, Ra[i], b, bn, Rb[i], w0, True)
                out[1, i, 9] = flat + 2 * ti.max(va, vb)    # 3: a flat start the closed forms decide
            out[0, i, 7] = 2 * (va + vb) + ok       # 1: the warm path decided this pose

    rng = np.random.default_rng(20261215)
    m = 1000
    ca, na, Ra, cb, nb, Rb = reference_pairs(rng, m)
    n = len(Ra)
    out = np.zeros((2, n, 10))
    run(ca, na, Ra, cb, nb, Rb, np.zeros((n, 2)), out, 1e-4)          # cold: the reference's own directions
    own = np.angle(out[1, :, 6] + 1j * out[1, :, 8])
    th = {"own": own, "near": own + rng.uniform(-0.1, 0.1, n), "random": rng.uniform(-np.pi, np.pi, n)}[start]
    warm = np.stack([np.cos(th), np.sin(th)], axis=1)
    run(ca, na, Ra, cb, nb, Rb, warm, out, 1e-4)
    new, ref = out
    g_ref = assert_same_squared_distances(new, ref)
    # the warm start handed on: where the search ran and A's point is on its rim, its direction
    w_new = new[:, 6] + 1j * new[:, 8]
    handed = (w_new != warm[:, 0] + 1j * warm[:, 1]) & (w_new != 0.0)
    assert handed.sum() > 0.2 * n
    assert np.allclose(np.abs(w_new[handed]), 1.0, rtol=0, atol=1e-15)     # unit directions
    d = np.angle(w_new[handed] / (ref[handed, 6] + 1j * ref[handed, 8]))
    # a unique minimiser: not intersecting cores, and not parallel faces
    # (a region is closest, and a warm start may be certified anywhere in it)
    parallel = np.linalg.norm(np.cross(na, nb), axis=1) < 1e-6
    close = (ref[handed, 7] == 1) & (g_ref[handed] > 1e-12) & ~parallel[handed]
    assert np.abs(d[close]).max() < 1e-6
    if start != "random":                    # the warm path decides many poses the closed forms leave
        assert np.mean(new[:, 7] == 1) > 0.5             # measured: 0.65 (own, near)
    # flat starts left to the closed forms are among the poses checked above
    assert np.sum(ref[:, 9] == 3) > 0


def test_warm_bracket_certifies_lens_corners(probe, monkeypatch):
    # Where the warm Newton steps fail (here: none allowed, WARM_ITERS = 0),
    # rim_warm brackets the arc of +-h/2 about the warm start and refines
    # in it. What it certifies is the closest pair (the reference's squared
    # distance), and from a start near the reference's angle it certifies
    # most stacked poses, which would otherwise go to the closed forms and
    # the full rim scan.
    import taichi as ti
    from ticeboom.engine import geometry as geo
    monkeypatch.setattr(geo.warm, "WARM_ITERS", 0)

    @ti.kernel
    def run(pose: ti.types.ndarray(), Ra: ti.types.ndarray(), Rb: ti.types.ndarray(),
            warm: ti.types.ndarray(), out: ti.types.ndarray(), tol: ti.f64):
        for i in range(Ra.shape[0]):
            a, an, b, bn = ti.math.vec3(0.0), ti.math.vec3(0.0), ti.math.vec3(0.0), ti.math.vec3(0.0)
            for m in ti.static(range(3)):       # pose rows: ca, na, cb, nb
                a[m], an[m], b[m], bn[m] = pose[i, m], pose[i, 3 + m], pose[i, 6 + m], pose[i, 9 + m]
            rpa, rpb, rf, rpc, rsn, rgc = disk_disk_reference(a, an, Ra[i], b, bn, Rb[i], tol)
            ok, p, q, g, w = geo.rim_warm(a, an, Ra[i], b, bn, Rb[i],
                                         ti.math.vec2(ti.cos(warm[i]), ti.sin(warm[i])))
            for k in ti.static(range(3)):        # (p, q) of the warm path, (pa, pb) of the reference
                out[0, i, k], out[0, i, 3 + k] = p[k], q[k]
                out[1, i, k], out[1, i, 3 + k] = rpa[k], rpb[k]
            out[0, i, 6] = ok
            rw = geo.rim_direction(rpa, a, an)
            out[1, i, 6] = ti.atan2(rw[1], rw[0])

    rng = np.random.default_rng(20261218)
    m = 1000
    ca, na, Ra, cb, nb, Rb = reference_pairs(rng, m)
    pose = np.concatenate([ca, na, cb, nb], axis=1)
    n = len(Ra)
    out = np.zeros((2, n, 7))
    run(pose, Ra, Rb, np.zeros(n), out, 1e-4)
    warm = out[1, :, 6] + rng.uniform(-0.1, 0.1, n)
    run(pose, Ra, Rb, warm, out, 1e-4)
    new, ref = out
    ok = new[:, 6] == 1
    assert_same_squared_distances(new[ok], ref[ok])
    fam = np.repeat([0, 1, 2], m)
    assert np.mean(ok[fam == 0]) > 0.9 and np.mean(ok[fam == 1]) > 0.5   # measured: 1.0 and 0.62
    assert not ok.all()                          # and it is not a blanket yes


@pytest.mark.parametrize("probe_size", [None, 1e-12])
def test_flat_probe_certifies_lens_corners_from_the_face_side(probe, monkeypatch, probe_size):
    # Two stacked floes tilted by up to 1e-4 rad, whose closest pair is a
    # lens corner (neither closed form applies, A's rim to B's rim). The nearest of the warm
    # starts 2e-6..5e-5 rad from the reference's rim point where A's rim is
    # over B's face is a flat start (g'' < WARM_FLAT R^2), as on the settled disk pack.
    # _flat_probe certifies it: the reference's squared distance and point.
    # With a probe too small to bracket the minimum (1e-12 rad), every such
    # start is handed to the closed forms instead (flat = 1): the test sees
    # which path ran.
    import taichi as ti
    from ticeboom.engine import geometry as geo
    if probe_size is not None:
        monkeypatch.setattr(geo.warm, "WARM_FLAT_PROBE", probe_size)

    @ti.kernel
    def run(ca: ti.types.ndarray(), na: ti.types.ndarray(), cb: ti.types.ndarray(), nb: ti.types.ndarray(),
            R: ti.f64, out: ti.types.ndarray()):
        for i in range(ca.shape[0]):
            a = ti.math.vec3(ca[i, 0], ca[i, 1], ca[i, 2])
            an = ti.math.vec3(na[i, 0], na[i, 1], na[i, 2])
            b = ti.math.vec3(cb[i, 0], cb[i, 1], cb[i, 2])
            bn = ti.math.vec3(nb[i, 0], nb[i, 1], nb[i, 2])
            rpa, rpb, rf, rpc, rsn, rgc = disk_disk_reference(a, an, R, b, bn, R, 1e-4)
            va, p1, q1, g1 = geo.rim_over_face(a, an, R, b, bn, R)
            vb, p2, q2, g2 = geo.rim_over_face(b, bn, R, a, an, R)
            rw = geo.rim_direction(rpa, a, an)
            u0, v0 = geo.perpendicular_basis(an)
            dd0 = 1e300                                    # g'' at the chosen start
            w0 = rw
            for e in ti.static([-5e-5, 5e-5, -2e-5, 2e-5, -5e-6, 5e-6, -2e-6, 2e-6]):
                # the nearest flat start (A's rim over B's face) to the reference's point
                w = ti.math.vec2(ti.cos(e) * rw[0] - ti.sin(e) * rw[1], ti.cos(e) * rw[1] + ti.sin(e) * rw[0])
                u = w[0] * u0 + w[1] * v0
                v = w[0] * v0 - w[1] * u0
                _, d, dd = geo._rim_eval2(a, u, v, R, 1.0, 0.0, b, bn, R)
                if dd < geo.WARM_FLAT * R * R:
                    dd0 = dd
                    w0 = w
            ok, p, q, g, wo, flat = geo.rim_warm_flat(a, an, R, b, bn, R, w0, True)
            out[i, 0] = (rpa - rpb).norm_sqr()
            out[i, 1] = g
            out[i, 2] = (p - rpa).norm()
            out[i, 3] = ok
            out[i, 4] = flat
            out[i, 5] = dd0 / (R * R)
            out[i, 6] = va + vb + 2 * (1 - geo.on_rim(rpa, a, R)) + 4 * (1 - geo.on_rim(rpb, b, R))
            okr, pr, qr, gr, wr = geo.rim_warm(a, an, R, b, bn, R, rw)
            out[i, 7] = okr

    rng = np.random.default_rng(20261218)
    m = 400
    R1, R2 = R_FLOE, R2_FLOE
    na, nb = tilted_normals(rng, m, 1e-4), tilted_normals(rng, m, 1e-4)
    na, nb = na * np.sign(na[:, 2:]), nb * np.sign(nb[:, 2:])     # both facing up
    off = rng.uniform(0.6 * R1, 1.6 * R1, m)
    ang = rng.uniform(0.0, 2 * np.pi, m)
    ca = rng.uniform(-1.0, 1.0, (m, 3))
    cb = ca + np.stack([off * np.cos(ang), off * np.sin(ang), 2 * R2 - rng.uniform(0.0, 0.004, m)], 1)
    out = np.zeros((m, 8))
    run(ca, na, cb, nb, R1, out)
    # rim to rim, no closed form, certified from A's rim at the reference's
    # own point (elsewhere B's rim over A's face is nearest, and A's search
    # rightly certifies nothing), and a flat start
    corner = (out[:, 6] == 0) & (out[:, 7] == 1) & (out[:, 5] < geo.WARM_FLAT)
    assert corner.sum() > 0.1 * m, corner.sum()
    c = out[corner]
    if probe_size is None:
        assert np.all(c[:, 3] == 1) and np.all(c[:, 4] == 0)          # certified by the probe
        np.testing.assert_allclose(c[:, 1], c[:, 0], rtol=1e-12, atol=1e-18)
        assert c[:, 2].max() < 1e-9
    else:
        assert np.all(c[:, 3] == 0) and np.all(c[:, 4] == 1)          # left to the closed forms
