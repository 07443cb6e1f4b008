"""Narrow phase (ticeboom.engine.geometry through GeometryProbe) against an
independent brute-force reference.

Reference (shared by the tests, see ``ref_distance``):
  d(A, B) = min_{x in A} |x - P_B(x)|, where P_B is the closed-form nearest
  point of core B (disk: project onto the plane, clamp radially to R;
  segment: clamp the axial coordinate to [-L, L]; R = 0 disk: the point).
  x is parametrised over core A (disk: x = c + r (cos th e1 + sin th e2),
  r in [0, R]; segment: x = c + s a, s in [-L, L]). The squared distance is
  sampled on a dense grid (33 x 144 / 2001 points), the best point is zoomed
  in on (9 x 9 sub-grids, 60 levels), then polished by alternating projections
  between the two convex cores; this is done over A and over B and the
  smaller value kept. Poses still uncertified get L-BFGS-B (bounds on r or s,
  analytic gradient 2 (x - P_B(x)) . dx/dparam) from several grid starts.
  Every positive reference distance is certified by weak duality: for unit v,
      d(A, B) >= -h_B(-v) - h_A(v),   h_S(v) = max_{y in S} v.y
  (disk: v.c + R |v - (v.m) m|; segment: v.c + L |v.a|), with v = the
  reference direction (q_B - q_A)/|q_B - q_A| or its snaps onto the kinks of
  h (normals, axis-perpendiculars); the reference must lie within CERT = 1e-10 m
  of that lower bound, so it is proven good to 1e-10 m.
  Intersection of cores (distance 0) is decided in closed form (chords of
  both disks on the line where their planes meet; segment through the disk).

Poses that once exposed defects (intersecting disks behind a local maximum,
a segment nearly parallel over a face, near-parallel crossing segments) are kept
as regression tests.
"""
import numpy as np
import pytest
from scipy.optimize import minimize

import ticeboom
from geometry_reference import disk_disk_reference

N_PROBE = 400
R_FLOE = 0.0625          # paper's floe core radius (m)
TOL_D = 1e-9             # implementation vs reference distance (m)
TOL_ON = 1e-12           # closest point lies on its core (m)
CERT = 1e-10             # reference duality gap (m): reference good to 1e-10


# ----------------------------------------------------------------------------
# fixtures / probe helper
# ----------------------------------------------------------------------------
@pytest.fixture(scope="module")
def probe():
    ticeboom.init(threads=2)
    from ticeboom.engine.probe import GeometryProbe
    return GeometryProbe(N_PROBE)


def run(probe, kind, ca, na, Ra, cb, nb, Rb=None, tol=1e-4):
    """Pad the m poses to the probe size, evaluate, return the first m rows."""
    ca, na, cb, nb = (np.atleast_2d(np.asarray(v, float)) for v in (ca, na, cb, nb))
    m = max(len(ca), len(na), len(cb), len(nb))
    ca, na, cb, nb = (np.broadcast_to(v, (m, 3)) for v in (ca, na, cb, nb))
    Ra = np.broadcast_to(np.asarray(Ra, float), (m,))
    Rb = np.broadcast_to(np.asarray(0.0 if Rb is None else Rb, float), (m,))
    assert m <= N_PROBE

    def pad(v):
        out = np.repeat(v[:1], N_PROBE, axis=0)
        out[:m] = v
        return out

    res = probe.closest(kind, pad(ca), pad(na), pad(Ra), pad(cb), pad(nb), pad(Rb), tol=tol)
    return {k: np.asarray(v)[:m] for k, v in res.items()}


# ----------------------------------------------------------------------------
# independent reference
# ----------------------------------------------------------------------------
def unit(v):
    v = np.asarray(v, float)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def rand_unit(rng, m):
    return unit(rng.normal(size=(m, 3)))


def basis(n):
    """Orthonormal e1, e2 perpendicular to each unit n (rows)."""
    n = np.atleast_2d(n)
    k = np.argmin(np.abs(n), axis=1)
    a = np.zeros_like(n)
    a[np.arange(len(n)), k] = 1.0
    e1 = unit(a - np.sum(a * n, axis=1, keepdims=True) * n)
    return e1, np.cross(n, e1)


def proj(shape, x, c, n, R):
    """Nearest point of core (shape, c, n, R) to x; broadcasts over leading axes."""
    d = x - c
    if shape == "seg":
        s = np.clip(np.sum(d * n, axis=-1, keepdims=True), -R[..., None], R[..., None])
        return c + s * n
    t = d - np.sum(d * n, axis=-1, keepdims=True) * n
    tl = np.linalg.norm(t, axis=-1, keepdims=True)
    with np.errstate(divide="ignore", invalid="ignore"):
        sc = np.where(tl > R[..., None], R[..., None] / tl, 1.0)
    return c + t * sc


def dist_to(shape, x, c, n, R):
    return np.linalg.norm(x - proj(shape, x, c, n, R), axis=-1)


def support(shape, v, c, n, R):
    """h_S(v) = max_{y in S} v.y."""
    vn = np.sum(v * n, axis=-1)
    if shape == "seg":
        return np.sum(v * c, axis=-1) + R * np.abs(vn)
    return np.sum(v * c, axis=-1) + R * np.linalg.norm(v - vn[..., None] * n, axis=-1)


def _points(shA, Z, c, n, e1, e2):
    """Points of core A at parameters Z (list of (m, G) arrays) -> (m, G, 3)."""
    if shA == "seg":
        return c[:, None] + Z[0][..., None] * n[:, None]
    return (c[:, None] + (Z[0] * np.cos(Z[1]))[..., None] * e1[:, None]
            + (Z[0] * np.sin(Z[1]))[..., None] * e2[:, None])


def _lbfgs(shA, z0, c, n, R, e1, e2, shB, B):
    """One L-BFGS-B refinement of |x(z) - P_B(x(z))|^2 (fallback stage)."""
    def f(z):
        if shA == "seg":
            x, dx = c + z[0] * n, [n]
        else:
            u = np.cos(z[1]) * e1 + np.sin(z[1]) * e2
            x, dx = c + z[0] * u, [u, z[0] * (-np.sin(z[1]) * e1 + np.cos(z[1]) * e2)]
        dv = x - proj(shB, x, *B)
        return dv @ dv, np.array([2.0 * dv @ g for g in dx])

    bounds = [(-R, R)] if shA == "seg" else [(0.0, R), (None, None)]
    z = minimize(f, z0, jac=True, method="L-BFGS-B", bounds=bounds,
                 options=dict(ftol=1e-30, gtol=1e-30, maxiter=300, maxls=30)).x
    return _points(shA, [np.array([[v]]) for v in z], c[None], n[None], e1[None], e2[None])[0, 0]


def _polish(shA, x, ca, na, Ra, shB, cb, nb, Rb, iters=500):
    """Alternating projections between the two convex cores (monotone)."""
    for _ in range(iters):
        x = proj(shA, proj(shB, x, cb, nb, Rb), ca, na, Ra)
    return x, proj(shB, x, cb, nb, Rb)


def grid_zoom(shA, ca, na, Ra, obj, levels=60):
    """Minimise obj(X) over core A for every pose (vectorised): dense grid over
    A's parameters (disk: 33 radii x 144 angles; segment: 2001 points), then
    `levels` zoom steps on a 9 (x 9) sub-grid whose half-width is halved each
    step (kept, i.e. the window moves, while the best point is on its edge).
    Returns (x_best (m, 3), grid starts for a fallback, (e1, e2))."""
    m = len(ca)
    e1, e2 = basis(na)
    if shA == "seg":
        Z = [np.linspace(-1.0, 1.0, 2001)[None, :] * Ra[:, None]]
        H = [Ra / 1000.0]
    else:
        rr, tt = np.meshgrid(np.linspace(0.0, 1.0, 33), np.linspace(0.0, 2 * np.pi, 144, endpoint=False))
        Z = [rr.ravel()[None, :] * Ra[:, None], np.broadcast_to(tt.ravel(), (m, rr.size))]
        H = [Ra / 32.0, np.full(m, 2 * np.pi / 144)]
    F = obj(_points(shA, Z, ca, na, e1, e2))
    order = np.argsort(F, axis=1)
    starts = [[Zc[np.arange(m), order[:, j]] for Zc in Z] for j in (0, 1, F.shape[1] // 50, F.shape[1] // 5)]
    z = [v.copy() for v in starts[0]]
    lin = np.linspace(-1.0, 1.0, 9)
    a, b = np.meshgrid(lin, lin)
    offs = [lin] if shA == "seg" else [a.ravel(), b.ravel()]
    lo, hi = (-Ra, Ra) if shA == "seg" else (0.0 * Ra, Ra)
    for _ in range(levels):
        Zs = [z[c][:, None] + 2 * H[c][:, None] * offs[c][None] for c in range(len(z))]
        Zs[0] = np.clip(Zs[0], lo[:, None], hi[:, None])
        j = np.argmin(obj(_points(shA, Zs, ca, na, e1, e2)), axis=1)
        z_new = [Zc[np.arange(m), j] for Zc in Zs]
        # shrink the window unless the best point sits on its edge (then move)
        for c in range(len(z)):
            edge = (np.abs(offs[c][j]) == 1.0)
            if c == 0:
                edge &= (z_new[0] > lo) & (z_new[0] < hi)
            H[c] = np.where(edge, H[c], 0.5 * H[c])
        z = z_new
    return _points(shA, [v[:, None] for v in z], ca, na, e1, e2)[:, 0], starts, (e1, e2)


def ref_distance(shA, ca, na, Ra, shB, cb, nb, Rb, skip=None):
    """Best (smallest; both are upper bounds) of minimising over A with the
    closed-form projection onto B and over B with the projection onto A;
    the L-BFGS-B fallback runs only for poses neither way certifies."""
    ca, na, cb, nb = (np.atleast_2d(np.asarray(v, float)) for v in (ca, na, cb, nb))
    m = len(ca)
    Ra = np.broadcast_to(np.asarray(Ra, float), (m,)).copy()
    Rb = np.broadcast_to(np.asarray(Rb, float), (m,)).copy()
    skip = np.zeros(m, bool) if skip is None else np.asarray(skip, bool)

    def both(sel, fallback):
        d1, qa1, qb1 = _ref_one_way(shA, ca[sel], na[sel], Ra[sel], shB, cb[sel], nb[sel], Rb[sel], fallback)
        d2, qb2, qa2 = _ref_one_way(shB, cb[sel], nb[sel], Rb[sel], shA, ca[sel], na[sel], Ra[sel], fallback)
        use2 = d2 < d1
        return (np.where(use2, d2, d1), np.where(use2[:, None], qa2, qa1), np.where(use2[:, None], qb2, qb1))

    d, qa, qb = np.full(m, np.nan), np.full((m, 3), np.nan), np.full((m, 3), np.nan)
    sel = ~skip
    d[sel], qa[sel], qb[sel] = both(sel, False)
    with np.errstate(invalid="ignore"):
        gap = certified(shA, ca, na, Ra, shB, cb, nb, Rb, d, qa, qb)
    redo = sel & ~(gap < CERT)
    if redo.any():
        d2, qa2, qb2 = both(redo, True)
        better = d2 < d[redo]
        idx = np.flatnonzero(redo)[better]
        d[idx], qa[idx], qb[idx] = d2[better], qa2[better], qb2[better]
    return d, qa, qb


def _ref_one_way(shA, ca, na, Ra, shB, cb, nb, Rb, fallback):
    """min over core A of |x - P_B(x)|: grid_zoom of the squared distance,
    alternating-projection polish and, with fallback, L-BFGS-B from several
    grid starts for poses whose duality gap is still above CERT."""
    Bp = (cb[:, None], nb[:, None], Rb[:, None])
    x, starts, (e1, e2) = grid_zoom(shA, ca, na, Ra, lambda X: dist_to(shB, X, *Bp) ** 2)
    x, q = _polish(shA, x, ca, na, Ra, shB, cb, nb, Rb)
    d = np.linalg.norm(q - x, axis=1)
    if not fallback:
        return d, x, q
    with np.errstate(invalid="ignore"):
        gap = certified(shA, ca, na, Ra, shB, cb, nb, Rb, d, x, q)
    for i in np.flatnonzero(~(gap < CERT)):
        for zs in starts:
            xi = _lbfgs(shA, np.array([v[i] for v in zs]), ca[i], na[i], Ra[i], e1[i], e2[i], shB,
                        (cb[i], nb[i], Rb[i]))
            xi, qi = _polish(shA, xi, ca[i], na[i], Ra[i], shB, cb[i], nb[i], Rb[i], iters=100)
            di = np.linalg.norm(qi - xi)
            with np.errstate(invalid="ignore"):
                gi = certified(shA, ca[i], na[i], Ra[i], shB, cb[i], nb[i], Rb[i], di, xi, qi)[0]
            if di < d[i]:
                d[i], x[i], q[i] = di, xi, qi
            if gi < CERT:
                break
    return d, x, q


def certified(shA, ca, na, Ra, shB, cb, nb, Rb, d, qa, qb):
    """Duality gap d - max_v (-h_B(-v) - h_A(v)) over a few unit v: the
    direction (qb - qa)/d and its snaps onto the kinks of the support
    functions (a disk normal; perpendicular to a segment axis; both axes),
    where face-like contacts have their optimal v."""
    v0 = unit(qb - qa)
    cands = [v0]

    def snap(v, sh, n):
        if sh == "disk":
            return np.sign(np.sum(v * n, axis=-1, keepdims=True) + 1e-300) * n
        return unit(v - np.sum(v * n, axis=-1, keepdims=True) * n)

    cands += [snap(v0, shA, na), snap(v0, shB, nb)]
    if shA == shB == "seg":
        w = unit(np.cross(na, nb))
        cands.append(np.sign(np.sum(v0 * w, axis=-1, keepdims=True) + 1e-300) * w)
    with np.errstate(invalid="ignore"):
        lb = np.max([np.nan_to_num(-support(shB, -v, cb, nb, Rb) - support(shA, v, ca, na, Ra), nan=-np.inf)
                     for v in cands], axis=0)
    return np.atleast_1d(d - lb)


def disks_intersect(ca, na, Ra, cb, nb, Rb):
    """Closed form: the planes meet on the line L; both disks cut L in chords;
    the cores intersect iff the chords overlap (non-parallel planes only)."""
    u = np.cross(na, nb)
    s = np.linalg.norm(u, axis=1)
    u = u / s[:, None]
    # a point p0 of L: solve na.p = na.ca, nb.p = nb.cb, u.p = u.ca
    M = np.stack([na, nb, u], axis=1)
    rhs = np.stack([np.sum(na * ca, 1), np.sum(nb * cb, 1), np.sum(u * ca, 1)], axis=1)
    p0 = np.linalg.solve(M, rhs[..., None])[..., 0]

    def chord(c, R):
        w = p0 - c
        b = np.sum(w * u, 1)
        disc = b * b - (np.sum(w * w, 1) - R * R)
        r = np.sqrt(np.maximum(disc, 0.0))
        return -b - r, -b + r, disc

    a0, a1, da = chord(ca, Ra)
    b0, b1, db = chord(cb, Rb)
    return (da > 0) & (db > 0) & (np.maximum(a0, b0) < np.minimum(a1, b1))


def seg_crosses_disk(c, n, R, cs, a, L):
    """Segment (cs, a, L) hits the disk (c, n, R): crossing of the plane within
    the segment and within the radius."""
    den = np.sum(a * n, 1)
    s = np.sum((c - cs) * n, 1) / den
    x = cs + s[:, None] * a
    return (np.abs(s) <= L) & (np.linalg.norm(x - c, axis=1) < R)


def check_on_cores(res, shA, ca, na, Ra, shB, cb, nb, Rb):
    da = dist_to(shA, res["pa"], ca, na, np.broadcast_to(Ra, (len(ca),)))
    assert np.all(da < TOL_ON), f"pa off core A by {da.max():.3e}"
    if shB == "plane":
        db = np.abs(np.sum((res["pb"] - cb) * nb, 1))
    else:
        db = dist_to(shB, res["pb"], cb, nb, np.broadcast_to(Rb, (len(cb),)))
    assert np.all(db < TOL_ON), f"pb off core B by {db.max():.3e}"


SHAPES = {"disk-disk": ("disk", "disk"), "disk-segment": ("disk", "seg"),
          "segment-disk": ("seg", "disk"), "segment-segment": ("seg", "seg")}


def compare(probe, kind, ca, na, Ra, cb, nb, Rb, intersect=None, tol=1e-4):
    """Probe vs certified reference. Where the cores intersect (closed form),
    only dist < TOL_D is required."""
    shA, shB = SHAPES[kind]
    m = len(ca)
    Ra = np.broadcast_to(np.asarray(Ra, float), (m,))
    Rb = np.broadcast_to(np.asarray(Rb, float), (m,))
    res = run(probe, kind, ca, na, Ra, cb, nb, Rb, tol=tol)
    check_on_cores(res, shA, ca, na, Ra, shB, cb, nb, Rb)
    hit = np.zeros(m, bool) if intersect is None else np.asarray(intersect)
    d, qa, qb = ref_distance(shA, ca, na, Ra, shB, cb, nb, Rb, skip=hit)
    pos = ~hit
    gap = certified(shA, ca[pos], na[pos], Ra[pos], shB, cb[pos], nb[pos], Rb[pos], d[pos], qa[pos], qb[pos])
    assert np.all(gap < CERT), f"reference not certified: gap {gap.max():.3e} at {np.flatnonzero(pos)[np.argmax(gap)]}"
    assert np.all(res["dist"][hit] < TOL_D), f"intersecting cores, dist {res['dist'][hit].max():.3e}"
    err = np.abs(res["dist"] - d)
    bad = np.flatnonzero(pos & (err >= TOL_D))
    assert bad.size == 0, (f"{kind}: {bad.size} poses off the reference, worst {err[bad].max():.3e} m at "
                           f"{bad[np.argmax(err[bad])]}; first bad pose: ca={ca[bad[0]].tolist()} "
                           f"na={na[bad[0]].tolist()} Ra={Ra[bad[0]]} cb={cb[bad[0]].tolist()} "
                           f"nb={nb[bad[0]].tolist()} Rb={Rb[bad[0]]} dist={res['dist'][bad[0]]!r} ref={d[bad[0]]!r}")
    return res, d, qa, qb


# ----------------------------------------------------------------------------
# pose generators
# ----------------------------------------------------------------------------
def rotation(rng):
    """Random proper rotation matrix (QR of a Gaussian matrix)."""
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    return q if np.linalg.det(q) > 0 else -q


def rodrigues(axis, angle):
    k = unit(axis)
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K


def random_pairs(rng, m, shA, shB):
    """Centres within 0.15 m, random orientations; floe radius R_FLOE for half
    the disks, 0.02..0.0625 m for the rest; segment half-lengths 0.03..0.15 m."""
    ca = rng.uniform(-0.05, 0.05, (m, 3))
    cb = ca + rand_unit(rng, m) * rng.uniform(0.0, 0.15, (m, 1))
    na, nb = rand_unit(rng, m), rand_unit(rng, m)

    def radius(sh):
        if sh == "seg":
            return rng.uniform(0.03, 0.15, m)
        return np.where(np.arange(m) % 2 == 0, R_FLOE, rng.uniform(0.02, R_FLOE, m))

    return ca, na, radius(shA), cb, nb, radius(shB)


def transform(Q, t, *vecs_pts):
    """Rotate/translate: arguments alternate ('p', array) for points and
    ('v', array) for directions."""
    out = []
    for kind, a in vecs_pts:
        a = np.atleast_2d(a) @ Q.T
        out.append(a + t if kind == "p" else a)
    return out


# ----------------------------------------------------------------------------
# 1. random poses against the certified reference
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
# 2. special families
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
# 3. edge / flat flags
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


# ----------------------------------------------------------------------------
# 4. symmetry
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
# 5. translation invariance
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


# ----------------------------------------------------------------------------
# 6. disk_disk against the former algorithm (disk_disk_reference)
# ----------------------------------------------------------------------------
R2_FLOE = 0.0075         # flume floe dilation radius (m)


def _tilted(rng, m, amax):
    """Unit normals tilted from +z by 0..amax about random horizontal axes
    (a quarter of them exactly vertical)."""
    a = rng.uniform(0.0, amax, m)
    a[rng.uniform(size=m) < 0.25] = 0.0
    ph = rng.uniform(0.0, 2 * np.pi, m)
    n = np.stack([np.sin(a) * np.cos(ph), np.sin(a) * np.sin(ph), np.cos(a)], 1)
    return n * rng.choice([-1.0, 1.0], (m, 1))


def reference_pairs(rng, m):
    """Poses for disk_disk vs disk_disk_reference, m of each family:
    nearly coplanar rim-rim flume floes (tilts 0..0.2 rad, core gap
    2 R2 - 2 mm .. 2 R2 + 5 mm, i.e. dilated surfaces -2 mm .. +5 mm around
    touching, heights +-5 mm), stacked face over face (tilts 0..0.2 rad,
    lateral offset 0..2 R1, vertical 2 R2 - 2 mm .. 2 R2 + 5 mm above the
    rim point) and random orientations (random_pairs)."""
    R1, R2 = R_FLOE, R2_FLOE
    # rim-rim
    na1, nb1 = _tilted(rng, m, 0.2), _tilted(rng, m, 0.2)
    ang = rng.uniform(0.0, 2 * np.pi, m)
    Rb1 = np.where(np.arange(m) % 4 == 3, rng.uniform(0.03, R1, m), R1)
    D = R1 + Rb1 + 2 * R2 + rng.uniform(-0.002, 0.005, m)
    ca1 = rng.uniform(-1.0, 1.0, (m, 3))
    cb1 = ca1 + np.stack([D * np.cos(ang), D * np.sin(ang), rng.uniform(-0.005, 0.005, m)], 1)
    # stacked
    na2, nb2 = _tilted(rng, m, 0.2), _tilted(rng, m, 0.2)
    off = rng.uniform(0.0, 2 * R1, m)
    ang = rng.uniform(0.0, 2 * np.pi, m)
    Rb2 = np.where(np.arange(m) % 4 == 3, rng.uniform(0.03, R1, m), R1)
    h = 2 * R2 + rng.uniform(-0.002, 0.005, m) + R1 * np.abs(np.sin(np.arccos(np.abs(na2[:, 2]))))
    ca2 = rng.uniform(-1.0, 1.0, (m, 3))
    cb2 = ca2 + np.stack([off * np.cos(ang), off * np.sin(ang), h], 1)
    # random
    ca3, na3, Ra3, cb3, nb3, Rb3 = random_pairs(rng, m, "disk", "disk")
    cat = np.concatenate
    return (cat([ca1, ca2, ca3]), cat([na1, na2, na3]), cat([np.full(m, R1), np.full(m, R1), Ra3]),
            cat([cb1, cb2, cb3]), cat([nb1, nb2, nb3]), cat([Rb1, Rb2, Rb3]))


def assert_same_squared_distances(new, ref):
    """Rows (pa, pb, ...) of a fast and a reference search: the squared
    distances |pa - pb|^2 agree to 1e-12 relative (+1e-18 m^2). Returns the
    reference's."""
    g_new = np.sum((new[:, 0:3] - new[:, 3:6]) ** 2, 1)
    g_ref = np.sum((ref[:, 0:3] - ref[:, 3:6]) ** 2, 1)
    err = np.abs(g_new - g_ref)
    bad = np.flatnonzero(err > 1e-12 * g_ref + 1e-18)
    assert bad.size == 0, f"{bad.size} squared distances off, worst {err[bad].max():.3e} at {bad[0]}"
    return g_ref


def test_disk_disk_matches_reference(probe):
    # The fast disk_disk (closed forms first, Newton refinement) must find
    # the fixed point of the former algorithm: squared distance to 1e-12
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
    # most stacked poses, which before went to the closed forms and the
    # full rim scan.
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
    na, nb = _tilted(rng, m, 1e-4), _tilted(rng, m, 1e-4)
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
