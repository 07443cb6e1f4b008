"""The narrow phase's tests' shared pieces: a runner for GeometryProbe, an
independent brute-force reference, pose generators (tests/test_geometry_*.py).

Reference (``ref_distance``):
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
"""
import numpy as np
from scipy.optimize import minimize

N_PROBE = 400
R_FLOE = 0.0625          # paper's floe core radius (m)
TOL_D = 1e-9             # implementation vs reference distance (m)
TOL_ON = 1e-12           # closest point lies on its core (m)
CERT = 1e-10             # reference duality gap (m): reference good to 1e-10
R2_FLOE = 0.0075         # flume floe dilation radius (m)


# ----------------------------------------------------------------------------
# probe runner (the probe fixture: tests/conftest.py)
# ----------------------------------------------------------------------------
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
# poses for disk_disk against disk_disk_reference
# ----------------------------------------------------------------------------
def tilted_normals(rng, m, amax):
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
    na1, nb1 = tilted_normals(rng, m, 0.2), tilted_normals(rng, m, 0.2)
    ang = rng.uniform(0.0, 2 * np.pi, m)
    Rb1 = np.where(np.arange(m) % 4 == 3, rng.uniform(0.03, R1, m), R1)
    D = R1 + Rb1 + 2 * R2 + rng.uniform(-0.002, 0.005, m)
    ca1 = rng.uniform(-1.0, 1.0, (m, 3))
    cb1 = ca1 + np.stack([D * np.cos(ang), D * np.sin(ang), rng.uniform(-0.005, 0.005, m)], 1)
    # stacked
    na2, nb2 = tilted_normals(rng, m, 0.2), tilted_normals(rng, m, 0.2)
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
