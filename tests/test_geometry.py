"""Narrow phase (ticeboom.engine.geometry through GeometryProbe) against an
independent brute-force reference.

Reference (shared by all tests, see ``ref_distance``):
  d(A, B) = min_{x in A} |x - P_B(x)|, where P_B is the closed-form nearest
  point of core B (disk: project onto the plane, clamp radially to R;
  segment: clamp the axial coordinate to [-L, L]; point: itself).
  x is parametrised over core A (disk: x = c + r (cos th e1 + sin th e2),
  r in [0, R]; segment: x = c + s a, s in [-L, L]); the squared distance is
  sampled on a dense grid and the best grid points are refined by L-BFGS-B
  (bounds on r or s, analytic gradient 2 (x - P_B(x)) . dx/dparam).
  Every positive reference distance is certified by weak duality: with
  n = (q_B - q_A)/|q_B - q_A| from the reference points,
      d(A, B) >= -h_B(-n) - h_A(n),   h_S(n) = max_{y in S} n.y
  (disk: n.c + R |n - (n.m) m|; segment: n.c + L |n.a|), so the reference is
  bracketed, to 1e-11 m, between that bound and its own value.
  Intersection of cores (distance 0) is decided in closed form (chords of
  both disks on the line where their planes meet; segment through the disk).
"""
import numpy as np
import pytest
from scipy.optimize import minimize

import ticeboom

N_PROBE = 400
R_FLOE = 0.0625          # paper's floe core radius (m)
TOL_D = 1e-9             # implementation vs reference distance (m)
TOL_ON = 1e-12           # closest point lies on its core (m)
CERT = 1e-11             # reference duality gap (m)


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


def _polish(shA, x, ca, na, Ra, shB, cb, nb, Rb, iters=200):
    """Alternating projections between the two convex cores (monotone)."""
    for _ in range(iters):
        x = proj(shA, proj(shB, x, cb, nb, Rb), ca, na, Ra)
    return x, proj(shB, x, cb, nb, Rb)


def ref_distance(shA, ca, na, Ra, shB, cb, nb, Rb, skip=None):
    """Brute-force min distance between core A and core B, per pose.
    Returns (d, qa, qb) with qa on A and qb on B. Stages: dense grid over
    A's parameters, 40 levels of local zoom (9 x 9 sub-grid, half-width
    halved each level), alternating-projection polish; poses whose duality
    gap is still above CERT are refined by L-BFGS-B from several grid starts.
    Poses in skip (intersecting cores) are left as nan."""
    ca, na, cb, nb = (np.atleast_2d(np.asarray(v, float)) for v in (ca, na, cb, nb))
    m = len(ca)
    Ra = np.broadcast_to(np.asarray(Ra, float), (m,)).copy()
    Rb = np.broadcast_to(np.asarray(Rb, float), (m,)).copy()
    todo = np.ones(m, bool) if skip is None else ~np.asarray(skip, bool)
    ca, na, Ra, cb, nb, Rb = ca[todo], na[todo], Ra[todo], cb[todo], nb[todo], Rb[todo]
    k = len(ca)
    e1, e2 = basis(na)
    Bp = (cb[:, None], nb[:, None], Rb[:, None])
    # --- dense grid ---
    if shA == "seg":
        Z = [np.linspace(-1.0, 1.0, 2001)[None, :] * Ra[:, None]]
        H = [Ra / 1000.0]
    else:
        rr, tt = np.meshgrid(np.linspace(0.0, 1.0, 33), np.linspace(0.0, 2 * np.pi, 144, endpoint=False))
        Z = [rr.ravel()[None, :] * Ra[:, None], np.broadcast_to(tt.ravel(), (k, rr.size))]
        H = [Ra / 32.0, np.full(k, 2 * np.pi / 144)]
    F = dist_to(shB, _points(shA, Z, ca, na, e1, e2), *Bp) ** 2
    order = np.argsort(F, axis=1)
    grid_starts = [[Zc[np.arange(k), order[:, j]] for Zc in Z] for j in (0, 1, F.shape[1] // 50, F.shape[1] // 5)]
    # --- vectorised zoom around the best grid point ---
    z = [v.copy() for v in grid_starts[0]]
    lin = np.linspace(-1.0, 1.0, 9)
    for _ in range(40):
        if shA == "seg":
            Zs = [np.clip(z[0][:, None] + H[0][:, None] * 2 * lin[None], -Ra[:, None], Ra[:, None])]
        else:
            a, b = np.meshgrid(lin, lin)
            Zs = [np.clip(z[0][:, None] + H[0][:, None] * 2 * a.ravel()[None], 0.0, Ra[:, None]),
                  z[1][:, None] + H[1][:, None] * 2 * b.ravel()[None]]
        Fs = dist_to(shB, _points(shA, Zs, ca, na, e1, e2), *Bp)
        j = np.argmin(Fs, axis=1)
        z = [Zc[np.arange(k), j] for Zc in Zs]
        H = [h * 0.5 for h in H]
    x = _points(shA, [v[:, None] for v in z], ca, na, e1, e2)[:, 0]
    x, q = _polish(shA, x, ca, na, Ra, shB, cb, nb, Rb)
    d = np.linalg.norm(q - x, axis=1)
    gap = certified(shA, ca, na, Ra, shB, cb, nb, Rb, d, x, q)
    # --- fallback: L-BFGS-B from several grid starts, then polish ---
    for i in np.flatnonzero(~(gap < CERT)):
        for zs in grid_starts:
            xi = _lbfgs(shA, np.array([v[i] for v in zs]), ca[i], na[i], Ra[i], e1[i], e2[i], shB,
                        (cb[i], nb[i], Rb[i]))
            xi, qi = _polish(shA, xi, ca[i], na[i], Ra[i], shB, cb[i], nb[i], Rb[i])
            di = np.linalg.norm(qi - xi)
            gi = certified(shA, ca[i], na[i], Ra[i], shB, cb[i], nb[i], Rb[i], di, xi, qi)[0]
            if di < d[i]:
                d[i], x[i], q[i] = di, xi, qi
            if gi < CERT:
                break
    d_out = np.full(m, np.nan)
    qa_out = np.full((m, 3), np.nan)
    qb_out = np.full((m, 3), np.nan)
    d_out[todo], qa_out[todo], qb_out[todo] = d, x, q
    return d_out, qa_out, qb_out


def certified(shA, ca, na, Ra, shB, cb, nb, Rb, d, qa, qb):
    """Duality gap d - (-h_B(-v) - h_A(v)) at v = (qb - qa)/d."""
    v = unit(qb - qa)
    return np.atleast_1d(d - (-support(shB, -v, cb, nb, Rb) - support(shA, v, ca, na, Ra)))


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
