"""The narrow phase (ticeboom.engine.geometry through GeometryProbe) on
families of poses with closed-form answers (stacked, coplanar, rim over
face, rim to rim, nearly parallel, tangent rims, segments over faces,
parallel and crossing segments, spheres) and its edge and face flags.
Some poses are pinned where the search is hard: intersecting disks behind
a local maximum, a segment nearly parallel over a face, near-parallel
crossing segments."""
import numpy as np

from geometry_helpers import (R_FLOE, SHAPES, TOL_D, basis, check_on_cores, compare, proj, rand_unit, rodrigues,
                              rotation, run, seg_crosses_disk, transform, unit)


# ----------------------------------------------------------------------------
# special families
# ----------------------------------------------------------------------------
def test_parallel_stacked(probe):
    # Parallel (and antiparallel) disks, vertical offset h = 0.015 m, lateral
    # offset D of the projected centres along e. Closed form:
    #   D < Ra + Rb: dist = h, face = 1, edges 0/0, pc = lens middle
    #       ca + (D - Rb + Ra)/2 e, or the centre of the smaller disk when
    #       D <= |Ra - Rb| (projected onto A's plane);
    #   D > Ra + Rb: dist = sqrt(h^2 + (D - Ra - Rb)^2), face 0, edges 1/1.
    rng = np.random.default_rng(20240606)
    h = 0.015
    rows = []
    for Rb in (R_FLOE, 0.04, 0.02, 0.08):
        for sgn in (1.0, -1.0):
            n = rand_unit(rng, 1)[0]
            e1, _ = basis(n)
            c = rng.uniform(-0.1, 0.1, 3)
            for D in np.r_[0.0, np.linspace(0.0011, 0.2011, 21)]:
                rows.append((c, n, c + h * n + D * e1[0], sgn * n, Rb, D, e1[0]))
    ca, na, cb, nb, Rb, D, e = (np.array([r[i] for r in rows]) for i in range(7))
    Ra = np.full(len(ca), R_FLOE)
    res = run(probe, "disk-disk", ca, na, Ra, cb, nb, Rb)
    check_on_cores(res, "disk", ca, na, Ra, "disk", cb, nb, Rb)
    ov = D < Ra + Rb
    np.testing.assert_allclose(res["dist"][ov], h, rtol=0, atol=1e-13)
    np.testing.assert_allclose(res["dist"][~ov], np.hypot(h, D - Ra - Rb)[~ov], rtol=0, atol=1e-13)
    np.testing.assert_array_equal(res["face"], ov.astype(int))
    np.testing.assert_array_equal(res["edge_a"][ov], 0)
    np.testing.assert_array_equal(res["edge_b"][ov], 0)
    np.testing.assert_array_equal(res["edge_a"][~ov], 1)
    np.testing.assert_array_equal(res["edge_b"][~ov], 1)
    # closest points along the common normal for face contacts
    assert np.linalg.norm(np.cross(res["pb"] - res["pa"], na), axis=1)[ov].max() < 1e-13
    inside = D <= np.abs(Ra - Rb)
    lens = ca + (0.5 * (D - Rb + Ra))[:, None] * e
    smaller = np.where((Rb < Ra)[:, None], ca + D[:, None] * e, ca)
    pc_ref = np.where(inside[:, None], smaller, lens)
    np.testing.assert_allclose(res["pc"][ov], pc_ref[ov], rtol=0, atol=1e-13)


def test_coplanar_disks(probe):
    # Same plane, centres D apart: D > Ra + Rb => dist = D - Ra - Rb,
    # pa = ca + Ra e, pb = cb - Rb e (unique), edges 1/1, face 0;
    # D < Ra + Rb => the cores overlap: dist = 0, face 1, pc = lens middle.
    rng = np.random.default_rng(20240607)
    rows = []
    for _ in range(6):
        n = rand_unit(rng, 1)[0]
        e = unit(np.cross(n, rand_unit(rng, 1)[0]))
        c = rng.uniform(-0.1, 0.1, 3)
        Rb = rng.uniform(0.02, 0.07)
        for D in (0.05, 0.1, R_FLOE + Rb + 1e-6, R_FLOE + Rb + 0.01, 0.2, 0.3):
            rows.append((c, n, c + D * e, n, Rb, D, e))
    ca, na, cb, nb, Rb, D, e = (np.array([r[i] for r in rows]) for i in range(7))
    Ra = np.full(len(ca), R_FLOE)
    res = run(probe, "disk-disk", ca, na, Ra, cb, nb, Rb)
    check_on_cores(res, "disk", ca, na, Ra, "disk", cb, nb, Rb)
    ap = D > Ra + Rb
    np.testing.assert_allclose(res["dist"][ap], (D - Ra - Rb)[ap], rtol=0, atol=1e-13)
    np.testing.assert_allclose(res["pa"][ap], (ca + Ra[:, None] * e)[ap], rtol=0, atol=1e-12)
    np.testing.assert_allclose(res["pb"][ap], (cb - Rb[:, None] * e)[ap], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(res["edge_a"][ap], 1)
    np.testing.assert_array_equal(res["edge_b"][ap], 1)
    np.testing.assert_array_equal(res["face"], (~ap).astype(int))
    assert np.all(res["dist"][~ap] < 1e-12)
    lens = ca + (0.5 * (D - Rb + Ra))[:, None] * e
    inside = D <= np.abs(Ra - Rb)
    pc_ref = np.where(inside[:, None], np.where((Rb < Ra)[:, None], cb, ca), lens)
    np.testing.assert_allclose(res["pc"][~ap], pc_ref[~ap], rtol=0, atol=1e-13)


def test_edge_on_rim_over_face(probe):
    # A horizontal (z up), B vertical (normal in the xy-plane) with its lowest
    # rim point (x0, y0, g) above A's face: dist = g, pa = (x0, y0, 0),
    # pb = (x0, y0, g); edge_a = 0 (face side), edge_b = 1 (rim side).
    # Then the whole configuration is rotated/translated, and A/B swapped.
    rng = np.random.default_rng(20240608)
    rows = []
    for k in range(24):
        Q = np.eye(3) if k < 6 else rotation(rng)
        t = rng.uniform(-1, 1, 3) if k >= 6 else np.zeros(3)
        g = (0.005, 1e-4, 1e-7, 0.0)[k % 4]
        Rb = (R_FLOE, 0.03)[k % 2]
        r0, ph, phi = rng.uniform(0, R_FLOE - 0.002), rng.uniform(0, 2 * np.pi), rng.uniform(0, 2 * np.pi)
        x0 = np.array([r0 * np.cos(ph), r0 * np.sin(ph), 0.0])
        nb = np.array([np.cos(phi), np.sin(phi), 0.0])
        ca, na, cb, nbv, pa, pb = transform(Q, t, ("p", np.zeros(3)), ("v", [0, 0, 1.0]),
                                            ("p", x0 + [0, 0, Rb + g]), ("v", nb), ("p", x0),
                                            ("p", x0 + [0, 0, g]))
        rows.append((ca[0], na[0], cb[0], nbv[0], Rb, g, pa[0], pb[0]))
    ca, na, cb, nb, Rb, g, pa, pb = (np.array([r[i] for r in rows]) for i in range(8))
    Ra = np.full(len(ca), R_FLOE)
    res = run(probe, "disk-disk", ca, na, Ra, cb, nb, Rb)
    check_on_cores(res, "disk", ca, na, Ra, "disk", cb, nb, Rb)
    # touching (g = 0): dist < TOL_D; separated: to 1e-12
    atol = np.where(g == 0.0, TOL_D, 1e-12)
    assert np.all(np.abs(res["dist"] - g) < atol), res["dist"] - g
    # the minimiser softens as g -> 0 (distance quadratic along the rim):
    # positions to 1e-10, or 1e-6 when touching
    patol = np.where(g == 0.0, 1e-6, 1e-10)[:, None]
    assert np.all(np.abs(res["pa"] - pa) < patol) and np.all(np.abs(res["pb"] - pb) < patol)
    np.testing.assert_array_equal(res["edge_a"], 0)
    np.testing.assert_array_equal(res["edge_b"], 1)
    np.testing.assert_array_equal(res["face"], 0)
    sw = run(probe, "disk-disk", cb, nb, Rb, ca, na, Ra)
    assert np.all(np.abs(sw["dist"] - g) < atol), sw["dist"] - g
    np.testing.assert_array_equal(sw["edge_a"], 1)
    np.testing.assert_array_equal(sw["edge_b"], 0)


def test_edge_on_rim_to_rim(probe):
    # A horizontal at the origin; B vertical in the plane y = 0 (normal y),
    # centre (xb, 0, zb) with xb > Ra. Projecting onto the xz-plane maps A to
    # the segment [-Ra, Ra] x {0}, so dist = sqrt((xb - Ra)^2 + zb^2) - Rb,
    # pa = (Ra, 0, 0) and pb = cb + Rb (pa - cb)/|pa - cb|: rim to rim.
    rng = np.random.default_rng(20240609)
    rows = []
    for k in range(30):
        Q = np.eye(3) if k < 10 else rotation(rng)
        t = np.zeros(3) if k < 10 else rng.uniform(-1, 1, 3)
        Rb = rng.uniform(0.02, 0.07)
        zb = (0.0, 0.5 * Rb, Rb, Rb + 0.01, 0.002)[k % 5]
        gap = (0.01, 1e-4, 1e-6)[k % 3]
        xb = R_FLOE + np.sqrt((Rb + gap) ** 2 - zb ** 2) if zb < Rb + gap else R_FLOE + 0.003
        cb0 = np.array([xb, 0.0, zb])
        pa0 = np.array([R_FLOE, 0.0, 0.0])
        pb0 = cb0 + Rb * unit(pa0 - cb0)
        d = np.linalg.norm(pa0 - cb0) - Rb
        ca, na, cb, nb, pa, pb = transform(Q, t, ("p", np.zeros(3)), ("v", [0, 0, 1.0]), ("p", cb0),
                                           ("v", [0, 1.0, 0]), ("p", pa0), ("p", pb0))
        rows.append((ca[0], na[0], cb[0], nb[0], Rb, d, pa[0], pb[0]))
    ca, na, cb, nb, Rb, d, pa, pb = (np.array([r[i] for r in rows]) for i in range(8))
    Ra = np.full(len(ca), R_FLOE)
    res = run(probe, "disk-disk", ca, na, Ra, cb, nb, Rb)
    check_on_cores(res, "disk", ca, na, Ra, "disk", cb, nb, Rb)
    np.testing.assert_allclose(res["dist"], d, rtol=0, atol=1e-13)
    np.testing.assert_allclose(res["pa"], pa, rtol=0, atol=1e-9)
    np.testing.assert_allclose(res["pb"], pb, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(res["edge_a"], 1)
    np.testing.assert_array_equal(res["edge_b"], 1)


def test_nearly_parallel(probe):
    # A horizontal, B (radius 0.03) tilted by alpha about a random horizontal
    # axis, centre at height h above A with its projection inside A.
    # Closed form: B's lowest point p = cb - Rb t/|t| (t = z - (z.nb) nb,
    # |t| = sin alpha) lies over A's face: dist = h - Rb sin(alpha),
    # pb = p, pa = its foot. face = 1 iff sin(alpha) < tol (then edges 0/0
    # and pc = projection of cb, the smaller disk lying inside); otherwise
    # edge_b = 1, edge_a = 0. Overhanging offsets: certified reference.
    rng = np.random.default_rng(20240610)
    h, Rb = 0.015, 0.03
    alphas = np.array([1e-6, 3e-6, 1e-5, 3e-5, 9e-5, 2e-4, 5e-4, 1e-3])
    rows = []
    for al in alphas:
        for _ in range(5):
            ax = np.array([*unit(rng.normal(size=2)), 0.0])
            nb = rodrigues(ax, al) @ [0, 0, 1.0]
            o = rng.uniform(0, 0.03) * np.array([*unit(rng.normal(size=2)), 0.0])
            rows.append((o + [0, 0, h], nb, al))
    cb, nb, al = (np.array([r[i] for r in rows]) for i in range(3))
    k = len(cb)
    ca, na = np.zeros((k, 3)), np.tile([0, 0, 1.0], (k, 1))
    Ra = np.full(k, R_FLOE)
    res = run(probe, "disk-disk", ca, na, Ra, cb, nb, Rb)
    check_on_cores(res, "disk", ca, na, Ra, "disk", cb, nb, Rb)
    np.testing.assert_allclose(res["dist"], h - Rb * np.sin(al), rtol=0, atol=1e-13)
    face = np.sin(al) < 1e-4
    np.testing.assert_array_equal(res["face"], face.astype(int))
    np.testing.assert_array_equal(res["edge_b"], (~face).astype(int))
    np.testing.assert_array_equal(res["edge_a"], 0)
    t = na - np.sum(na * nb, 1, keepdims=True) * nb
    p = cb - Rb * unit(t)
    nf = ~face  # unique closest points (for face contacts the minimiser set is almost flat)
    np.testing.assert_allclose(res["pb"][nf], p[nf], rtol=0, atol=1e-8)
    np.testing.assert_allclose(res["pc"][face], (cb * [1, 1, 0])[face], rtol=0, atol=1e-13)
    # overhanging: compare with the certified reference, both orders
    o = rng.uniform(0.04, 0.1, (k, 1)) * np.c_[unit(rng.normal(size=(k, 2))), np.zeros(k)]
    cb2 = o + [0, 0, h]
    compare(probe, "disk-disk", ca, na, Ra, cb2, nb, Rb)
    compare(probe, "disk-disk", cb2, nb, Rb, ca, na, Ra)


def test_rim_rim_nearly_tangent(probe):
    # Rims tangent at P = (Ra, 0, 0) with common tangent y, B's plane spanned
    # by y and w = (cos b, 0, sin b), B pushed out by g along x:
    #   cb = P + g x + Rb w, nb = y x w. Every point of B has x >= Ra + g and A
    #   has x <= Ra, touching only at P and P + g x: dist = g, pa = P,
    #   pb = P + g x, edges 1/1 (b = 0 is the coplanar case).
    rng = np.random.default_rng(20240611)
    rows = []
    for k, (b, g) in enumerate([(b, g) for b in (0.0, 1e-3, 0.3, 1.0, 1.5) for g in (1e-3, 1e-5, 1e-7)] * 2):
        Q = np.eye(3) if k < 15 else rotation(rng)
        t = np.zeros(3) if k < 15 else rng.uniform(-1, 1, 3)
        Rb = (R_FLOE, 0.03, 0.05)[k % 3]
        w = np.array([np.cos(b), 0.0, np.sin(b)])
        P = np.array([R_FLOE, 0.0, 0.0])
        ca, na, cb, nb, pa, pb = transform(Q, t, ("p", np.zeros(3)), ("v", [0, 0, 1.0]),
                                           ("p", P + [g, 0, 0] + Rb * w), ("v", np.cross([0, 1.0, 0], w)),
                                           ("p", P), ("p", P + [g, 0, 0]))
        rows.append((ca[0], na[0], cb[0], nb[0], Rb, g, pa[0], pb[0]))
    ca, na, cb, nb, Rb, g, pa, pb = (np.array([r[i] for r in rows]) for i in range(8))
    Ra = np.full(len(ca), R_FLOE)
    res = run(probe, "disk-disk", ca, na, Ra, cb, nb, Rb)
    check_on_cores(res, "disk", ca, na, Ra, "disk", cb, nb, Rb)
    np.testing.assert_allclose(res["dist"], g, rtol=0, atol=TOL_D)
    # tangency makes the minimiser soft: positions to sqrt-of-precision
    np.testing.assert_allclose(res["pa"], pa, rtol=0, atol=1e-6)
    np.testing.assert_allclose(res["pb"], pb, rtol=0, atol=1e-6)
    np.testing.assert_array_equal(res["edge_a"], 1)
    np.testing.assert_array_equal(res["edge_b"], 1)
    np.testing.assert_array_equal(res["face"], 0)


def test_segment_parallel_to_face(probe):
    # Segment horizontal at height h over horizontal disk A: for x in A,
    # y on the segment |x - y|^2 = h^2 + |x_2d - y_2d|^2, so
    #   dist = sqrt(h^2 + max(0, dist2d(ca, segment) - Ra)^2)
    # (dist2d: planar point-to-segment). Both orders, random rigid motions.
    rng = np.random.default_rng(20240612)
    rows = []
    for k in range(40):
        h = (0.01, 1e-4, 0.03, 1e-7)[k % 4]
        L = rng.uniform(0.03, 0.15)
        u = np.array([*unit(rng.normal(size=2)), 0.0])
        c2 = rng.uniform(-0.2, 0.2, 2)
        cs = np.array([*c2, h])
        s = np.clip(-(cs[:2] @ u[:2]), -L, L)
        d2 = np.linalg.norm(cs[:2] + s * u[:2])
        d = np.hypot(h, max(0.0, d2 - R_FLOE))
        Q = np.eye(3) if k < 10 else rotation(rng)
        t = np.zeros(3) if k < 10 else rng.uniform(-1, 1, 3)
        ca, na, cb, nb = transform(Q, t, ("p", np.zeros(3)), ("v", [0, 0, 1.0]), ("p", cs), ("v", u))
        rows.append((ca[0], na[0], cb[0], nb[0], L, d))
    ca, na, cb, nb, L, d = (np.array([r[i] for r in rows]) for i in range(6))
    Ra = np.full(len(ca), R_FLOE)
    assert np.sum(d == np.array([(0.01, 1e-4, 0.03, 1e-7)[k % 4] for k in range(40)])) > 10
    for kind, A, B in (("disk-segment", (ca, na, Ra), (cb, nb, L)), ("segment-disk", (cb, nb, L), (ca, na, Ra))):
        res = run(probe, kind, *A, *B)
        shA, shB = SHAPES[kind]
        check_on_cores(res, shA, *A, shB, *B)
        np.testing.assert_allclose(res["dist"], d, rtol=0, atol=1e-13, err_msg=kind)


def test_segment_nearly_parallel_to_face(probe):
    # Disk A horizontal at the origin; segment B (half-length 0.15) through
    # (xc, y0, h) along unit(1, 0, tau): nearly parallel to the face.
    # Reference: certified brute force (both orders of the probe).
    hs, taus, y0s, xcs = (1e-4, 1e-3, 1e-2), (1e-8, 1e-7, 1e-6, 1e-5, 1e-4, 1e-3), (0.0, 0.02, 0.04, 0.06), \
        (0.0, 0.05, 0.1)
    h, tau, y0, xc = (np.array(v, float) for v in zip(*[(a, b, c, d) for a in hs for b in taus for c in y0s
                                                          for d in xcs]))
    k = len(h)
    ca, na, Ra = np.zeros((k, 3)), np.tile([0, 0, 1.0], (k, 1)), np.full(k, R_FLOE)
    cb, nb, L = np.stack([xc, y0, h], 1), unit(np.stack([np.ones(k), np.zeros(k), tau], 1)), np.full(k, 0.15)
    hit = seg_crosses_disk(ca, na, Ra, cb, nb, L)
    compare(probe, "disk-segment", ca, na, Ra, cb, nb, L, intersect=hit)
    compare(probe, "segment-disk", cb, nb, L, ca, na, Ra, intersect=hit)


def test_parallel_segments(probe):
    # Parallel (or antiparallel) segments, perpendicular offset h, axial
    # offset s: dist = sqrt(h^2 + max(0, |s| - La - Lb)^2); h = 0 with
    # |s| > La + Lb is the collinear case.
    rng = np.random.default_rng(20240613)
    rows = []
    for k in range(40):
        a = rand_unit(rng, 1)[0]
        w = unit(np.cross(a, rand_unit(rng, 1)[0]))
        La, Lb = rng.uniform(0.03, 0.15, 2)
        h = (0.02, 1e-5, 0.0, 0.05)[k % 4]
        s = rng.uniform(-0.4, 0.4)
        if h == 0.0:
            s = np.sign(s) * (La + Lb + abs(s) * 0.1 + 1e-6)
        ca = rng.uniform(-0.1, 0.1, 3)
        rows.append((ca, a, La, ca + h * w + s * a, a * (1 if k % 3 else -1), Lb,
                     np.hypot(h, max(0.0, abs(s) - La - Lb))))
    ca, na, La, cb, nb, Lb, d = (np.array([r[i] for r in rows]) for i in range(7))
    res = run(probe, "segment-segment", ca, na, La, cb, nb, Lb)
    check_on_cores(res, "seg", ca, na, La, "seg", cb, nb, Lb)
    np.testing.assert_allclose(res["dist"], d, rtol=0, atol=1e-13)
    ov = np.abs(np.sum((cb - ca) * na, 1)) < La + Lb
    # overlapping: the closest points are joined by the common perpendicular
    assert np.abs(np.sum((res["pb"] - res["pa"]) * na, 1))[ov].max() < 1e-13


def _crossing_segments(angles):
    """A: centre 0, axis x, half-length 0.1; B (half-length 0.1) at angle a
    to A in the same plane, through (0.09, 0, 0) at its parameter 0.05: the
    cores cross there, the true distance is 0."""
    nb = np.stack([np.cos(angles), np.sin(angles), np.zeros(len(angles))], 1)
    cb = np.array([0.09, 0.0, 0.0]) - 0.05 * nb
    k = len(angles)
    return np.zeros((k, 3)), np.tile([1.0, 0, 0], (k, 1)), np.full(k, 0.1), cb, nb, np.full(k, 0.1)


def test_nearly_parallel_coplanar_segments(probe):
    # Crossing segments at small angles 3e-6..0.1 rad: dist < TOL_D, and the
    # closest points are the crossing point (0.09, 0, 0).
    args = _crossing_segments(np.array([3e-6, 1e-5, 1e-4, 1e-3, 0.1]))
    res = run(probe, "segment-segment", *args)
    check_on_cores(res, "seg", *args[:3], "seg", *args[3:])
    assert np.all(res["dist"] < TOL_D), f"dist {res['dist']}"
    # crossing point: den = a e sin^2(angle) loses digits (relative eps/sin^2),
    # so positions only to 1e-5 m at 3e-6 rad
    np.testing.assert_allclose(res["pa"], np.tile([0.09, 0, 0], (5, 1)), rtol=0, atol=1e-5)


def test_nearly_parallel_crossing_segments_below_parallel_threshold(probe):
    # Same construction as above, angles 1e-7..5e-7 rad: true distance 0.
    args = _crossing_segments(np.array([1e-7, 3e-7, 5e-7]))
    res = run(probe, "segment-segment", *args)
    assert np.all(res["dist"] < TOL_D), f"dist {res['dist']}"


def test_segment_end_over_disk_centre(probe):
    # Segment's near end exactly at ca + h na, axis u = cos(b) na + sin(b) e
    # pointing away (b < pi/2): dist = h, pa = ca (interior, edge_a = 0),
    # pb = that end. b = pi/2 (segment parallel over the face, from the centre
    # outwards): dist = h for the whole covered part, face = 1 and, documented
    # in geometry.disk_segment, pc = middle of the covered interval
    # = ca + min(2L, Ra)/2 e.
    rng = np.random.default_rng(20240614)
    rows = []
    for k in range(24):
        n = rand_unit(rng, 1)[0]
        h = (0.01, 1e-6, 0.05)[k % 3]
        tilt = (0.0, 0.3, 1.2, np.pi / 2)[k % 4]
        e1 = basis(n)[0][0]
        u = np.cos(tilt) * n + np.sin(tilt) * e1
        if tilt == np.pi / 2:
            u = e1
        L = rng.uniform(0.02, 0.15)
        ca = rng.uniform(-0.1, 0.1, 3)
        end = ca + h * n
        rows.append((ca, n, end + L * u, u, L, h, end, tilt == np.pi / 2, ca + 0.5 * min(2 * L, R_FLOE) * e1))
    ca, na, cb, nb, L, h, end, flat, pc = (np.array([r[i] for r in rows]) for i in range(9))
    Ra = np.full(len(ca), R_FLOE)
    res = run(probe, "disk-segment", ca, na, Ra, cb, nb, L)
    check_on_cores(res, "disk", ca, na, Ra, "seg", cb, nb, L)
    np.testing.assert_allclose(res["dist"], h, rtol=0, atol=1e-13)
    np.testing.assert_allclose(res["pa"][~flat], ca[~flat], rtol=0, atol=1e-12)
    np.testing.assert_allclose(res["pb"][~flat], end[~flat], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(res["edge_a"], 0)
    np.testing.assert_array_equal(res["face"], flat.astype(int))
    np.testing.assert_allclose(res["pc"][flat], pc[flat], rtol=0, atol=1e-12)
    sw = run(probe, "segment-disk", cb, nb, L, ca, na, Ra)
    np.testing.assert_allclose(sw["dist"], h, rtol=0, atol=1e-13)
    np.testing.assert_allclose(sw["pa"][~flat], end[~flat], rtol=0, atol=1e-12)
    np.testing.assert_allclose(sw["pb"][~flat], ca[~flat], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(sw["edge_b"], 0)


def test_sphere_vs_disk(probe):
    # R = 0 core is a point: dist = |p - P_disk(p)| with the closed form
    # P_disk(p) = c + t min(1, R/|t|), t = (p - c) - ((p - c).n) n;
    # the disk's edge flag is 1 iff |t| > R. Sphere as B, as A, and both.
    rng = np.random.default_rng(20240615)
    k = 60
    c = rng.uniform(-0.05, 0.05, (k, 3))
    n = rand_unit(rng, k)
    p = c + rand_unit(rng, k) * rng.uniform(0.0, 0.15, (k, 1))
    nr = rand_unit(rng, k)
    q = proj("disk", p, c, n, np.full(k, R_FLOE))
    d = np.linalg.norm(p - q, axis=1)
    dd = p - c
    tl = np.linalg.norm(dd - np.sum(dd * n, 1, keepdims=True) * n, axis=1)
    keep = np.abs(tl - R_FLOE) > 1e-6
    res = run(probe, "disk-disk", c, n, R_FLOE, p, nr, 0.0)
    np.testing.assert_allclose(res["dist"], d, rtol=0, atol=1e-13)
    np.testing.assert_allclose(res["pa"], q, rtol=0, atol=1e-12)
    np.testing.assert_allclose(res["pb"], p, rtol=0, atol=0)
    np.testing.assert_array_equal(res["edge_a"][keep], (tl > R_FLOE)[keep].astype(int))
    sw = run(probe, "disk-disk", p, nr, 0.0, c, n, R_FLOE)
    np.testing.assert_allclose(sw["dist"], d, rtol=0, atol=1e-13)
    np.testing.assert_allclose(sw["pb"], q, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(sw["edge_b"][keep], (tl > R_FLOE)[keep].astype(int))
    both = run(probe, "disk-disk", c, n, 0.0, p, nr, 0.0)
    np.testing.assert_allclose(both["dist"], np.linalg.norm(p - c, axis=1), rtol=0, atol=0)


# ----------------------------------------------------------------------------
# edge / flat flags
# ----------------------------------------------------------------------------
def test_edge_flags(probe):
    # Constructed contacts (rotated at random): rim to rim (coplanar apart)
    # -> 1/1; B's rim on A's face (B vertical over A) -> 0/1 and, swapped,
    # 1/0; stacked parallel face contact (overlapping projections) -> 0/0.
    rng = np.random.default_rng(20240616)
    ca, na, cb, nb, want = [], [], [], [], []
    for _ in range(10):
        Q, t = rotation(rng), rng.uniform(-1, 1, 3)
        cases = [(np.array([0.13, 0.0, 0.0]), [0, 0, 1.0], (1, 1)),
                 (np.array([0.01, 0.02, R_FLOE + 0.004]), [0.6, 0.8, 0.0], (0, 1)),
                 (np.array([0.05, -0.03, 0.01]), [0, 0, 1.0], (0, 0))]
        for cb0, nb0, w in cases:
            a, b, c, d = transform(Q, t, ("p", np.zeros(3)), ("v", [0, 0, 1.0]), ("p", cb0), ("v", nb0))
            ca.append(a[0]), na.append(b[0]), cb.append(c[0]), nb.append(d[0]), want.append(w)
    ca, na, cb, nb, want = map(np.array, (ca, na, cb, nb, want))
    res = run(probe, "disk-disk", ca, na, R_FLOE, cb, nb, R_FLOE)
    np.testing.assert_array_equal(res["edge_a"], want[:, 0])
    np.testing.assert_array_equal(res["edge_b"], want[:, 1])
    np.testing.assert_array_equal(res["face"], (want.sum(1) == 0).astype(int))
    sw = run(probe, "disk-disk", cb, nb, R_FLOE, ca, na, R_FLOE)
    np.testing.assert_array_equal(sw["edge_a"], want[:, 1])
    np.testing.assert_array_equal(sw["edge_b"], want[:, 0])
