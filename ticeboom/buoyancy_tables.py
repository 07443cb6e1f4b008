"""Submerged volume and centre of buoyancy of a dilated-disk ice floe.

Pure numpy (no Taichi).  SI units throughout: lengths in m, volumes in m^3,
angles in rad, densities in kg/m^3.

Geometry
--------
A floe is a *dilated disk*: the set of points within distance ``R2`` of a
flat core disk of radius ``R1 >= 0``.  Thickness ``h = 2 R2``, diameter
``2 (R1 + R2)``, volume::

    V = 2 pi R1^2 R2 + pi^2 R1 R2^2 + 4/3 pi R2^3        (floe_volume)

``R1 = 0`` is a sphere.  The water surface is ``z = 0`` (water below).  The
floe centre is at height ``zc`` (so ``-zc`` is the depth of the centre) and
its normal ``n`` (body z axis) makes the angle ``tilt`` with the vertical
``ez``.

Floe-attached 2-D frame
-----------------------
The centre of buoyancy ``b`` (centroid of the submerged part, relative to the
floe centre) is returned as ``(b_t, b_n)``:

* ``b_n = b . n``: offset along the floe normal;
* ``b_t = b . t`` with ``t = -(ez - (ez.n) n) / |ez - (ez.n) n|`` the unit
  in-plane vector pointing most downward (``t . ez = -sin(tilt)``).  At
  ``tilt = 0`` ``t`` is undefined and ``b_t = 0`` by symmetry.

The third component (along ``n x t``, horizontal) is zero by symmetry.
``tilt`` is reduced to ``[0, pi/2]``: only ``|tilt|`` matters (mod 2 pi), and
``tilt -> pi - tilt`` is the same body with ``n -> -n``, so ``b_n`` changes
sign (``t`` and ``b_t`` are unchanged).

Method (``submerged``)
----------------------
Slice the floe into planes normal to ``n`` (body coordinate ``s``).  The slice
at ``s in [-R2, R2]`` is exactly a disk of radius
``rho(s) = R1 + sqrt(R2^2 - s^2)`` (core cylinder plus half torus), and the
water half-space ``zc - a sin(tilt) + s cos(tilt) < 0`` cuts it along the
chord ``a = d(s) = (zc + s cos(tilt)) / sin(tilt)`` (``a`` = coordinate along
``t``).  The submerged part of each slice is a circular segment with exact
area and first moment::

    A  = rho^2 (acos x - x sqrt(1 - x^2)),   x = clip(d / rho, -1, 1)
    Ma = 2/3 rho^3 (1 - x^2)^(3/2)           (moment about the a axis)

so ``V_sub = int A ds``, ``V_sub b_t = int Ma ds``, ``V_sub b_n = int s A ds``.
The remaining 1-D integral is done with

1. ``s = R2 sin(psi)``, removing the square-root singularity of ``rho`` at
   the faces ``s = +-R2`` (integrand analytic in ``psi``);
2. splitting ``psi in [-pi/2, pi/2]`` at the *exact* points where the chord
   is tangent to a slice (``|d| = rho``).  They have closed forms:
   ``sin(psi - tilt) = (R1 sin(tilt) - zc) / R2`` and
   ``sin(psi + tilt) = -(zc + R1 sin(tilt)) / R2``; at ``tilt = 0`` they
   are the step ``s = -zc`` of the flat floe, integrated exactly;
3. on each sub-interval (tilt > 0) the map ``psi = psi_a + (psi_b - psi_a)
   u^2 (3 - 2u)`` followed by ``n``-point Gauss-Legendre in ``u``.  At a
   tangency the integrand behaves as ``(psi - psi0)^(3/2)``; the cubic map is
   quadratic at both ends and turns this into ``u^3`` times an analytic
   function, so every piece is analytic.  It also clusters nodes at
   ``psi = +-pi/2``, where tangencies of the analytic continuation (the inner
   sheet of the torus) can lie just outside the interval.  At tilt 0 the
   pieces are analytic with a plain step between them: identity map.

Order: the rule converges **exponentially** in ``n`` (error ~ 10^(-0.7 n)).
Measured for the paper floe, max over 400 random (zc, tilt) states of the
error in V_sub / V and in the moments V_sub b / (V (R1 + R2)), against
n = 80: 3e-2 (n = 4), 2e-4 (8), 4e-7 (12), 2.5e-10 (16), 7e-14 (20), round-off
(~1e-15) from n ~ 24; the tilted sphere against the exact cap gives the same
rate.  ``n = 20`` (default, 7 x 20 = 140 nodes per state) is at ~1e-13.
Without the splitting at tangencies the same rule is only algebraic
(measured ~ n^-2.5).

Tables
------
``BuoyancyTable.build`` tabulates ``submerged`` on a uniform grid in ``zc``
and ``tilt`` for bilinear interpolation by an engine; ``get_table`` caches
tables in-process.  See ``BuoyancyTable.to_flat`` for the flat float64 layout
meant for copying into device fields.

Capsules (dilated segments, boom logs)
--------------------------------------
``capsule_submerged``, ``CapsuleTable`` and ``get_capsule_table`` do the same
for a capsule: core segment of half-length ``L`` along the body axis ``n``
swept by a sphere of radius ``r`` (volume ``pi r^2 2L + 4/3 pi r^3``), in the
same frame (``b_t`` along ``t``, ``b_n`` along ``n``, tilt reduced to
``[0, pi/2]``).  The slices normal to ``n`` are disks of radius ``r`` on the
cylinder ``|s| <= L`` and ``sqrt(r^2 - (|s| - L)^2)`` on the caps; see
``capsule_submerged`` for the method and its measured convergence.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

__all__ = [
    "floe_volume",
    "flat_submerged_volume",
    "submerged",
    "draft_flat",
    "BuoyancyTable",
    "get_table",
    "clear_table_cache",
    "FLAT_HEADER_LEN",
    "FLAT_FORMAT_VERSION",
    "DEFAULT_N_QUAD",
    "capsule_volume",
    "capsule_horizontal_submerged",
    "capsule_submerged",
    "draft_capsule_horizontal",
    "CapsuleTable",
    "get_capsule_table",
    "CAPSULE_N_DEPTH",
    "CAPSULE_N_TILT",
]

#: Gauss-Legendre nodes per sub-interval used by default (7 sub-intervals).
DEFAULT_N_QUAD = 20
#: Version tag stored in ``to_flat()[0]``.
FLAT_FORMAT_VERSION = 1
#: Number of float64 header entries in ``to_flat()``.
FLAT_HEADER_LEN = 10

_HALF_PI = 0.5 * math.pi
_CHUNK = 2048  # points per vectorised block (bounds temporary memory)


# --------------------------------------------------------------------------
# closed forms
# --------------------------------------------------------------------------
def floe_volume(R1: float, R2: float) -> float:
    """Volume of the dilated disk [m^3]: 2 pi R1^2 R2 + pi^2 R1 R2^2 + 4/3 pi R2^3."""
    return (2.0 * math.pi * R1 ** 2 * R2 + math.pi ** 2 * R1 * R2 ** 2
            + 4.0 / 3.0 * math.pi * R2 ** 3)


def _check_shape(R1: float, R2: float) -> None:
    if not (R1 >= 0.0 and R2 > 0.0 and math.isfinite(R1) and math.isfinite(R2)):
        raise ValueError(f"need R1 >= 0 and R2 > 0 (finite), got R1={R1!r}, R2={R2!r}")


def flat_submerged_volume(R1: float, R2: float, zc):
    """Exact submerged volume [m^3] of a flat (tilt 0) floe with centre height ``zc`` [m].

    Slices normal to the (vertical) axis are disks of radius
    ``rho(s) = R1 + sqrt(R2^2 - s^2)``; the submerged slices are
    ``s in [-R2, clip(-zc, -R2, R2)]`` and ``int pi rho^2 ds = G(s)`` with
    ``G(s) = pi [(R1^2 + R2^2) s - s^3/3 + R1 (s sqrt(R2^2 - s^2) + R2^2 asin(s/R2))]``.
    Vectorised over ``zc``.
    """
    _check_shape(R1, R2)

    def G(s):
        return math.pi * ((R1 ** 2 + R2 ** 2) * s - s ** 3 / 3.0
                          + R1 * (s * np.sqrt(np.maximum(R2 ** 2 - s ** 2, 0.0))
                                  + R2 ** 2 * np.arcsin(np.clip(s / R2, -1.0, 1.0))))

    s_top = np.clip(-np.asarray(zc, dtype=np.float64), -R2, R2)
    out = G(s_top) - G(-R2)
    return out if np.ndim(out) else float(out)


# --------------------------------------------------------------------------
# quadrature
# --------------------------------------------------------------------------
_RULES: dict[int, tuple[np.ndarray, np.ndarray]] = {}


def _rule(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Gauss-Legendre rules on [0, 1] under two end maps.

    Returns ``(SIG, W)`` of shape (2, n): node positions ``sigma(u_k)`` and
    weights ``sigma'(u_k) w_k``; map 0 is ``sigma(u) = u``, map 1 the cubic
    ``sigma(u) = u^2 (3 - 2u)``, quadratic at both ends, which turns an end
    behaviour ``t^(3/2)`` into ``u^3`` (analytic).
    """
    if n not in _RULES:
        if n < 1:
            raise ValueError("n must be >= 1")
        x, w = np.polynomial.legendre.leggauss(n)
        u = 0.5 * (x + 1.0)
        w = 0.5 * w
        sig = np.stack([u, u * u * (3.0 - 2.0 * u)])
        dsig = np.stack([np.ones_like(u), 6.0 * u * (1.0 - u)])
        _RULES[n] = (sig, dsig * w)
    return _RULES[n]


def _reduce_tilt(tilt):
    """Map any tilt to [0, pi/2]; return (tilt_reduced, flip) with flip -> b_n changes sign."""
    th = np.mod(np.abs(np.asarray(tilt, dtype=np.float64)), 2.0 * math.pi)
    th = np.where(th > math.pi, 2.0 * math.pi - th, th)
    flip = th > _HALF_PI
    th = np.where(flip, math.pi - th, th)
    return th, flip


def _breakpoints(R1: float, R2: float, zc: np.ndarray, th: np.ndarray) -> np.ndarray:
    """Sorted psi break points (P, 8): the ends +-pi/2 and the tangencies |d| = rho."""
    st = np.sin(th)
    k1 = (R1 * st - zc) / R2          # sin(psi - th) = k1  (d = +rho)
    k2 = -(zc + R1 * st) / R2         # sin(psi + th) = k2  (d = -rho)
    cols = [np.full_like(zc, -_HALF_PI), np.full_like(zc, _HALF_PI)]
    for k, sh in ((k1, th), (k2, -th)):
        ok = np.abs(k) <= 1.0
        a = np.arcsin(np.clip(k, -1.0, 1.0))
        for c in (sh + a, sh + math.pi - a, sh - math.pi - a):
            cols.append(np.where(ok, c, -_HALF_PI))
    B = np.clip(np.stack(cols, axis=-1), -_HALF_PI, _HALF_PI)
    B.sort(axis=-1)
    return B


def _integrate(R1: float, R2: float, zc: np.ndarray, th: np.ndarray, n: int):
    """(V_sub, M_t, M_n) for 1-D arrays zc, th (th in [0, pi/2])."""
    SIG, WQ = _rule(n)
    B = _breakpoints(R1, R2, zc, th)                         # (P, 8)
    # tilt > 0: interior break points are tangencies |d| = rho (integrand
    # ~ t^(3/2)), and tangencies of the analytic continuation just beyond
    # psi = +-pi/2 (inner sheet of the torus) make the ends near-singular, so
    # every piece gets the cubic two-sided map.  tilt = 0: pieces are
    # analytic with plain steps between them -> identity map.
    idx = np.broadcast_to((th > 0.0).astype(np.intp)[:, None], (th.size, B.shape[1] - 1))
    a0 = B[:, :-1, None]                                     # (P, 7, 1)
    L = (B[:, 1:] - B[:, :-1])[:, :, None]
    psi = a0 + L * SIG[idx]                                  # (P, 7, n)
    w = (L * WQ[idx]) * (R2 * np.cos(psi))                   # d s = R2 cos(psi) d psi
    s = R2 * np.sin(psi)
    rho = R1 + R2 * np.cos(psi)
    st = np.sin(th)[:, None, None]
    ct = np.cos(th)[:, None, None]
    q = zc[:, None, None] + s * ct                           # submerged where a sin(th) > q
    den = st * rho
    with np.errstate(divide="ignore", invalid="ignore"):
        x = np.where(den > 0.0, q / den, np.sign(q))
    x = np.clip(x, -1.0, 1.0)
    one_m_x2 = np.maximum(1.0 - x * x, 0.0)
    sq = np.sqrt(one_m_x2)
    rho2 = rho * rho
    A = rho2 * (np.arccos(x) - x * sq)
    Ma = (2.0 / 3.0) * rho2 * rho * one_m_x2 * sq
    wA = w * A
    V = wA.sum(axis=(1, 2))
    Mt = (w * Ma).sum(axis=(1, 2))
    Mn = (wA * s).sum(axis=(1, 2))
    return V, Mt, Mn


def _dry_limit(R1: float, R2: float, th: np.ndarray):
    """Centre of buoyancy limit as V_sub -> 0 (lowest point / bottom face centroid)."""
    bt = np.where(th > 0.0, R1 + R2 * np.sin(th), 0.0)
    bn = -R2 * np.cos(th)
    return bt, bn


def submerged(R1: float, R2: float, zc, tilt, n: int = DEFAULT_N_QUAD):
    """Submerged volume and centre of buoyancy of a dilated-disk floe.

    Parameters
    ----------
    R1, R2 : float
        Core disk radius and sweep (sphere) radius [m]; ``R1 >= 0``, ``R2 > 0``.
    zc : float or array
        Height of the floe centre above the water surface ``z = 0`` [m].
    tilt : float or array
        Angle between the floe normal and the vertical [rad] (any value;
        reduced to ``[0, pi/2]`` as in the module docstring).  Broadcast with ``zc``.
    n : int
        Gauss-Legendre nodes per sub-interval (7 sub-intervals).  The error
        falls exponentially with ``n`` (~10^(-0.7 n)); the default 20 gives
        ~1e-13 relative, n >= 24 round-off.

    Returns
    -------
    (V_sub, b) : V_sub [m^3] with the broadcast shape; ``b`` [m] with shape
        ``V_sub.shape + (2,)`` holding ``(b_t, b_n)`` in the floe frame (see
        module docstring).  Scalars in give ``V_sub`` a float and ``b`` shape (2,).
        Where nothing is submerged ``b`` is the limit point (the lowest
        point of the floe, ``(R1 + R2 sin tilt, -R2 cos tilt)``, or the bottom
        face centre ``(0, -R2)`` at tilt 0).
    """
    _check_shape(float(R1), float(R2))
    R1 = float(R1)
    R2 = float(R2)
    zc_b, tilt_b = np.broadcast_arrays(np.asarray(zc, dtype=np.float64),
                                       np.asarray(tilt, dtype=np.float64))
    shape = zc_b.shape
    th, flip = _reduce_tilt(tilt_b.ravel())
    z = zc_b.ravel().astype(np.float64)
    P = z.size
    V = np.empty(P)
    Mt = np.empty(P)
    Mn = np.empty(P)
    for i in range(0, P, _CHUNK):
        sl = slice(i, i + _CHUNK)
        V[sl], Mt[sl], Mn[sl] = _integrate(R1, R2, z[sl], th[sl], int(n))
    Vtot = floe_volume(R1, R2)
    V = np.clip(V, 0.0, Vtot)
    wet = V > 1e-14 * Vtot
    bt0, bn0 = _dry_limit(R1, R2, th)
    with np.errstate(divide="ignore", invalid="ignore"):
        bt = np.where(wet, Mt / np.where(wet, V, 1.0), bt0)
        bn = np.where(wet, Mn / np.where(wet, V, 1.0), bn0)
    bn = np.where(flip, -bn, bn)
    b = np.stack([bt, bn], axis=-1)
    if shape == ():
        return float(V[0]), b[0]
    return V.reshape(shape), b.reshape(shape + (2,))


# --------------------------------------------------------------------------
# flat flotation
# --------------------------------------------------------------------------
def draft_flat(R1: float, R2: float, rho_ice: float = 920.0, rho_water: float = 1000.0) -> float:
    """Centre height ``zc`` [m] at which a flat floe floats: ``rho_w V_sub(zc) = rho_i V``.

    Root of the exact closed form ``flat_submerged_volume`` (strictly
    decreasing in ``zc`` on ``[-R2, R2]``) by bisection to ~1 ulp.  The draft
    (depth of the bottom face) is ``R2 - zc``, the freeboard ``R2 + zc``.
    Paper floe (R1 = 0.0625, R2 = 0.0075, 920/1000): zc = -6.19 mm, draft
    13.69 mm, freeboard 1.31 mm.
    """
    _check_shape(R1, R2)
    if not (0.0 < rho_ice < rho_water):
        raise ValueError("need 0 < rho_ice < rho_water for a floating floe")
    target = rho_ice / rho_water * floe_volume(R1, R2)
    lo, hi = -R2, R2          # f(lo) = V > target, f(hi) = 0 < target
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if mid == lo or mid == hi:
            break
        if flat_submerged_volume(R1, R2, mid) > target:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


# --------------------------------------------------------------------------
# tables
# --------------------------------------------------------------------------
@dataclass
class BuoyancyTable:
    """Tabulated ``submerged`` on a uniform (zc, tilt) grid.

    Attributes
    ----------
    R1, R2 : float          floe shape [m]
    zc : (n_depth,)         uniform centre heights [m], from ``-(R1+R2) - margin``
                            (fully submerged) to ``(R1+R2) + margin`` (fully dry)
    tilt : (n_tilt,)        uniform tilts [rad] on ``[0, pi/2]``
    volume : (n_depth, n_tilt)   submerged volume [m^3]
    b_t, b_n : (n_depth, n_tilt) centre of buoyancy in the floe frame [m]
    V_total : float         floe volume [m^3]
    n_quad : int            quadrature nodes per sub-interval used to build it

    ``lookup`` interpolates bilinearly.  Measured for the default grid
    (321 x 91, paper floe) against the direct ``submerged`` at random
    off-grid points: 99 % of the points within ``5e-4 V`` in volume and
    ``5e-4 V (R1+R2)`` in the moments ``V_sub b_t``, ``V_sub b_n``; worst case
    ``< 6e-3`` (about ``4e-3`` seen) at the flat-face kinks
    ``zc ~ +-R2`` for tilt below ~2 deg, where V_sub has a kink in zc and
    varies on a tilt scale ``|zc -+ R2| / R1``; ``< 1e-3`` for tilt > 0.1 rad.
    Use a finer grid (``n_depth``, ``n_tilt``) for more; the error is O(h^2)
    where V_sub is smooth and O(h) at the kinks.
    """

    R1: float
    R2: float
    zc: np.ndarray
    tilt: np.ndarray
    volume: np.ndarray
    b_t: np.ndarray
    b_n: np.ndarray
    V_total: float
    n_quad: int = DEFAULT_N_QUAD
    margin: float = 0.0
    _zc0: float = field(init=False, repr=False)
    _dzc: float = field(init=False, repr=False)
    _dtilt: float = field(init=False, repr=False)

    def __post_init__(self):
        self.zc = np.ascontiguousarray(self.zc, dtype=np.float64)
        self.tilt = np.ascontiguousarray(self.tilt, dtype=np.float64)
        shp = (self.zc.size, self.tilt.size)
        if self.zc.size < 2 or self.tilt.size < 2:
            raise ValueError("need at least 2 grid points per axis")
        for name in ("volume", "b_t", "b_n"):
            arr = np.ascontiguousarray(getattr(self, name), dtype=np.float64)
            if arr.shape != shp:
                raise ValueError(f"{name} has shape {arr.shape}, expected {shp}")
            setattr(self, name, arr)
        self._zc0 = float(self.zc[0])
        self._dzc = float(self.zc[1] - self.zc[0])
        self._dtilt = float(self.tilt[1] - self.tilt[0])
        if not (np.allclose(np.diff(self.zc), self._dzc, rtol=1e-9, atol=0)
                and np.allclose(np.diff(self.tilt), self._dtilt, rtol=1e-9, atol=0)
                and self._dzc > 0 and self._dtilt > 0 and abs(self.tilt[0]) < 1e-15):
            raise ValueError("grids must be uniform, increasing, tilt starting at 0")

    # ---------------------------------------------------------------- build
    @classmethod
    def build(cls, R1: float, R2: float, n_depth: int = 321, n_tilt: int = 91,
              margin: float | None = None, n_quad: int = DEFAULT_N_QUAD) -> "BuoyancyTable":
        """Tabulate on ``zc in [-(R1+R2)-margin, (R1+R2)+margin]`` x ``tilt in [0, pi/2]``.

        ``margin`` [m] defaults to ``0.02 (R1 + R2)``.  Default grid 321 x 91
        (depth step ~0.5 mm, tilt step 1 deg for the paper floe); builds in
        well under 2 s.
        """
        _check_shape(R1, R2)
        R = R1 + R2
        if margin is None:
            margin = 0.02 * R
        if margin < 0:
            raise ValueError("margin must be >= 0")
        zc = np.linspace(-R - margin, R + margin, int(n_depth))
        tilt = np.linspace(0.0, _HALF_PI, int(n_tilt))
        Z, T = np.meshgrid(zc, tilt, indexing="ij")
        V, b = submerged(R1, R2, Z, T, n=n_quad)
        return cls(R1=float(R1), R2=float(R2), zc=zc, tilt=tilt, volume=V,
                   b_t=b[..., 0], b_n=b[..., 1], V_total=floe_volume(R1, R2),
                   n_quad=int(n_quad), margin=float(margin))

    @property
    def shape(self) -> tuple[int, int]:
        return (self.zc.size, self.tilt.size)

    # --------------------------------------------------------------- lookup
    def lookup(self, zc, tilt):
        """Bilinear interpolation: ``(V_sub [m^3], b_t [m], b_n [m])``.

        Vectorised over broadcast ``zc`` [m] and ``tilt`` [rad].  ``tilt`` is
        reduced to ``[0, pi/2]`` (``b_n`` mirrored for ``tilt`` in
        ``(pi/2, pi]``).  ``zc`` outside the table is clamped to its ends, where
        the floe is fully submerged (``V_sub = V``, ``b = 0``) below and dry
        (``V_sub = 0``) above.
        """
        z, t = np.broadcast_arrays(np.asarray(zc, dtype=np.float64),
                                   np.asarray(tilt, dtype=np.float64))
        th, flip = _reduce_tilt(t)
        nd, nt = self.shape
        fi = np.clip((z - self._zc0) / self._dzc, 0.0, nd - 1.0)
        fj = np.clip(th / self._dtilt, 0.0, nt - 1.0)
        i0 = np.minimum(np.floor(fi).astype(np.intp), nd - 2)
        j0 = np.minimum(np.floor(fj).astype(np.intp), nt - 2)
        fx = fi - i0
        fy = fj - j0
        w00 = (1 - fx) * (1 - fy)
        w10 = fx * (1 - fy)
        w01 = (1 - fx) * fy
        w11 = fx * fy

        def interp(a):
            return (w00 * a[i0, j0] + w10 * a[i0 + 1, j0]
                    + w01 * a[i0, j0 + 1] + w11 * a[i0 + 1, j0 + 1])

        V = interp(self.volume)
        bt = interp(self.b_t)
        bn = np.where(flip, -1.0, 1.0) * interp(self.b_n)
        if V.ndim == 0:
            return float(V), float(bt), float(bn)
        return V, bt, bn

    # ---------------------------------------------------------------- export
    def as_arrays(self) -> dict:
        """Dict of contiguous float64 arrays / scalars for an engine.

        Keys: ``zc`` (n_depth,), ``tilt`` (n_tilt,), ``volume``, ``b_t``,
        ``b_n`` (n_depth, n_tilt), and scalars ``zc0``, ``dzc``, ``dtilt``
        [m, m, rad], ``V_total`` [m^3], ``R1``, ``R2`` [m].  Row index is
        depth: ``i = (zc - zc0) / dzc``, column ``j = tilt / dtilt``.
        """
        return {"zc": self.zc, "tilt": self.tilt, "volume": self.volume,
                "b_t": self.b_t, "b_n": self.b_n, "zc0": self._zc0,
                "dzc": self._dzc, "dtilt": self._dtilt, "V_total": self.V_total,
                "R1": self.R1, "R2": self.R2}

    def to_flat(self) -> np.ndarray:
        """One contiguous float64 array (for copying into a 1-D device field).

        Layout, with ``N = n_depth * n_tilt`` and ``H = FLAT_HEADER_LEN = 10``::

            [0] format version (1)     [1] n_depth     [2] n_tilt
            [3] zc0 [m]                [4] dzc [m]     [5] tilt0 = 0 [rad]
            [6] dtilt [rad]            [7] V_total [m^3]
            [8] R1 [m]                 [9] R2 [m]
            [H        : H +   N]  volume [m^3]
            [H +   N  : H + 2 N]  b_t [m]
            [H + 2 N  : H + 3 N]  b_n [m]

        Each block is row-major (C order): entry ``(i, j)`` (depth ``i``,
        tilt ``j``) is at ``block_start + i * n_tilt + j``.
        """
        nd, nt = self.shape
        head = np.array([FLAT_FORMAT_VERSION, nd, nt, self._zc0, self._dzc, 0.0,
                         self._dtilt, self.V_total, self.R1, self.R2], dtype=np.float64)
        return np.concatenate([head, self.volume.ravel(), self.b_t.ravel(), self.b_n.ravel()])

    @classmethod
    def from_flat(cls, flat) -> "BuoyancyTable":
        """Inverse of ``to_flat``."""
        flat = np.asarray(flat, dtype=np.float64)
        if int(flat[0]) != FLAT_FORMAT_VERSION:
            raise ValueError(f"unknown flat format version {flat[0]}")
        nd, nt = int(flat[1]), int(flat[2])
        zc0, dzc, _, dtilt, Vt, R1, R2 = (float(v) for v in flat[3:10])
        N = nd * nt
        H = FLAT_HEADER_LEN
        if flat.size != H + 3 * N:
            raise ValueError("flat array has the wrong length")
        blocks = [flat[H + k * N: H + (k + 1) * N].reshape(nd, nt).copy() for k in range(3)]
        R = R1 + R2
        return cls(R1=R1, R2=R2, zc=zc0 + dzc * np.arange(nd), tilt=dtilt * np.arange(nt),
                   volume=blocks[0], b_t=blocks[1], b_n=blocks[2], V_total=Vt,
                   margin=max(-zc0 - R, 0.0))


# --------------------------------------------------------------------------
# cache
# --------------------------------------------------------------------------
_CACHE: dict[tuple, BuoyancyTable] = {}


def _key(R1, R2, n_depth, n_tilt, margin, n_quad) -> tuple:
    # exact values: with keys rounded to 1e-12 m, a flume log's table (asked
    # for with L = 0.1385) was the one another caller had built for
    # L = 0.13849999999999998 when that came first, so a run's result
    # depended on what its process had built before (tests/test_sweep.py:
    # a sweep worker against the test process, 2e-10 apart in the boom heave)
    R = R1 + R2
    m = 0.02 * R if margin is None else margin
    return (float(R1), float(R2), int(n_depth), int(n_tilt), float(m), int(n_quad))


def get_table(R1: float, R2: float, n_depth: int = 321, n_tilt: int = 91,
              margin: float | None = None, n_quad: int = DEFAULT_N_QUAD) -> BuoyancyTable:
    """Cached ``BuoyancyTable.build``: the same object for the same shape and grid.

    Keyed by the exact ``(R1, R2, margin)`` and the integer grid sizes, so a
    table depends only on its own inputs; in-process only (no disk cache).  Treat the result as read-only.
    """
    key = _key(R1, R2, n_depth, n_tilt, margin, n_quad)
    tab = _CACHE.get(key)
    if tab is None:
        tab = BuoyancyTable.build(R1, R2, n_depth=n_depth, n_tilt=n_tilt,
                                  margin=margin, n_quad=n_quad)
        _CACHE[key] = tab
    return tab


def clear_table_cache() -> None:
    """Empty the in-process table cache."""
    _CACHE.clear()


# --------------------------------------------------------------------------
# capsules (dilated segments)
# --------------------------------------------------------------------------
#: Default capsule table grid: depth and tilt points (see ``CapsuleTable``).
CAPSULE_N_DEPTH = 641
CAPSULE_N_TILT = 361


def _check_capsule(L: float, r: float) -> None:
    if not (L >= 0.0 and r > 0.0 and math.isfinite(L) and math.isfinite(r)):
        raise ValueError(f"need L >= 0 and r > 0 (finite), got L={L!r}, r={r!r}")


def capsule_volume(L: float, r: float) -> float:
    """Capsule volume [m^3]: pi r^2 2L + 4/3 pi r^3 (``L`` half-length of the core, ``r`` radius, m)."""
    return math.pi * r ** 2 * 2.0 * L + 4.0 / 3.0 * math.pi * r ** 3


def capsule_horizontal_submerged(L: float, r: float, zc):
    """Exact submerged volume [m^3] and ``b_t`` [m] of a horizontal capsule (tilt pi/2).

    The cylinder's wet cross-section is the circular segment below ``z = 0``
    of a circle of radius ``r`` centred at height ``zc``: area
    ``r^2 acos(zc/r) - zc sqrt(r^2 - zc^2)``, first moment (downwards)
    ``2/3 (r^2 - zc^2)^(3/2)``; the two hemispherical caps together are the
    spherical cap of height ``h = r - zc``: ``pi h^2 (3r - h)/3``, centroid
    ``3 (2r - h)^2 / (4 (3r - h))`` below the centre.  ``b_t`` is the depth of
    the centre of buoyancy below the centre (``t = -ez``); ``b_n = 0`` by
    symmetry.  Where dry ``b_t = r`` (limit).  Vectorised over ``zc``.
    """
    _check_capsule(L, r)
    z = np.clip(np.asarray(zc, dtype=np.float64), -r, r)
    sq = np.sqrt(np.maximum(r * r - z * z, 0.0))
    seg = r * r * np.arccos(z / r) - z * sq
    mseg = (2.0 / 3.0) * sq ** 3
    h = r - z
    vcap = math.pi * h * h * (3.0 * r - h) / 3.0
    with np.errstate(divide="ignore", invalid="ignore"):
        dcap = np.where(h > 0, 3.0 * (2.0 * r - h) ** 2 / (4.0 * (3.0 * r - h)), r)
        V = 2.0 * L * seg + vcap
        b = np.where(V > 0, (2.0 * L * mseg + vcap * dcap) / np.where(V > 0, V, 1.0), r)
    if np.ndim(V) == 0:
        return float(V), float(b)
    return V, b


def draft_capsule_horizontal(L: float, r: float, rho_body: float = 550.0,
                             rho_water: float = 1000.0) -> float:
    """Centre height ``zc`` [m] at which a horizontal capsule floats: ``rho_w V_sub = rho_b V``.

    Bisection (to ~1 ulp) on the exact ``capsule_horizontal_submerged``
    (strictly decreasing on ``[-r, r]``).  Draft (depth of the lowest line)
    ``r - zc``.  Paper boom log (``L = 0.1385``, ``r = 0.014``) at 550 kg/m^3:
    ``zc = -1.0885 mm`` (draft 15.09 mm of the 28 mm diameter).
    """
    _check_capsule(L, r)
    if not (0.0 < rho_body < rho_water):
        raise ValueError("need 0 < rho_body < rho_water for a floating capsule")
    target = rho_body / rho_water * capsule_volume(L, r)
    lo, hi = -r, r
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if mid == lo or mid == hi:
            break
        if capsule_horizontal_submerged(L, r, mid)[0] > target:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def _segment(rho, q, st):
    """Wet circular segment ``a sin(th) > q`` of a disk of radius ``rho``: (area, a-moment)."""
    den = st * rho
    with np.errstate(divide="ignore", invalid="ignore"):
        # den = 0 (tilt 0 or a pole): slice wholly wet or dry (dry on the plane)
        x = np.where(den > 0.0, q / den, np.where(q >= 0.0, 1.0, -1.0))
    x = np.clip(x, -1.0, 1.0)
    one_m_x2 = np.maximum(1.0 - x * x, 0.0)
    sq = np.sqrt(one_m_x2)
    rho2 = rho * rho
    return rho2 * (np.arccos(x) - x * sq), (2.0 / 3.0) * rho2 * rho * one_m_x2 * sq


def _capsule_integrate(L: float, r: float, zc: np.ndarray, th: np.ndarray, n: int):
    """(V_sub, M_t, M_n) for 1-D arrays zc, th (th in [0, pi/2]).

    Pieces that are entirely wet or dry are integrated in closed form; the
    quadrature runs only on the states where the water plane cuts them.
    """
    SIG, WQ = _rule(n)
    P = zc.size
    st = np.sin(th)
    ct = np.maximum(np.cos(th), 1e-300)           # th <= pi/2 as a float: cos > 0
    cubic = (th > 0.0).astype(np.intp)            # tilt 0: pieces analytic, identity map
    r2 = r * r

    # ---- cylinder |s| <= L, rho = r.  x = (zc + s ct)/(r st) rises with s;
    # x = -1 at s1, +1 at s2: [-L, s1] fully wet (exact), [s1, s2] cut
    # (quadrature), [s2, L] dry.
    s1 = np.clip((-r * st - zc) / ct, -L, L)
    s2 = np.clip((r * st - zc) / ct, -L, L)
    V = math.pi * r2 * (s1 + L)
    Mt = np.zeros(P)
    Mn = 0.5 * math.pi * r2 * (s1 * s1 - L * L)
    k = np.flatnonzero(s2 > s1)
    if k.size:
        Ls = (s2 - s1)[k, None]
        s = s1[k, None] + Ls * SIG[cubic[k]]              # (K, n)
        w = Ls * WQ[cubic[k]]
        A, Ma = _segment(r, zc[k, None] + s * ct[k, None], st[k, None])
        V[k] += (w * A).sum(axis=1)
        Mt[k] += (w * Ma).sum(axis=1)
        Mn[k] += (w * A * s).sum(axis=1)

    # ---- caps: s = c + r sin(psi), rho = r cos(psi); upper c = +L, psi in
    # [0, pi/2]; lower c = -L, psi in [-pi/2, 0].  Chord tangent to a slice
    # (|d| = rho): sin(psi - th) = k (d = +rho), sin(psi + th) = k (d = -rho),
    # k = -(zc + c ct)/r.  a = asin(clip(k)); for |k| > 1 the same formulas
    # give the near-tangency (extremum) points, also used as break points.
    vh = 2.0 / 3.0 * math.pi * r ** 3
    for sg, lo, hi in ((1.0, 0.0, _HALF_PI), (-1.0, -_HALF_PI, 0.0)):
        c = sg * L
        zs = zc + c * ct                                  # sphere centre height
        # highest / lowest point of the hemisphere (pole or rim)
        top = zs + (r if sg > 0 else r * st)
        bot = zs - (r * st if sg > 0 else r)
        wet = top <= 0.0
        V += np.where(wet, vh, 0.0)
        Mn += np.where(wet, vh * (c + sg * 0.375 * r), 0.0)   # hemisphere centroid
        k = np.flatnonzero((bot < 0.0) & ~wet)
        if not k.size:
            continue
        thk = th[k]
        a = np.arcsin(np.clip(-zs[k] / r, -1.0, 1.0))
        if sg > 0:
            cand = (thk + a, a - thk, math.pi - a - thk)
        else:
            cand = (thk + a, thk - math.pi - a, a - thk)
        K = k.size
        cols = [np.full(K, lo), np.full(K, hi)] + [np.clip(v, lo, hi) for v in cand]
        B = np.sort(np.stack(cols, axis=-1), axis=-1)    # (K, 5)
        a0 = B[:, :-1, None]                              # (K, 4, 1)
        Lp = (B[:, 1:] - B[:, :-1])[:, :, None]
        idx = np.broadcast_to(cubic[k][:, None], (K, B.shape[1] - 1))
        psi = a0 + Lp * SIG[idx]                          # (K, 4, n)
        cp = np.cos(psi)
        w = (Lp * WQ[idx]) * (r * cp)                     # ds = r cos(psi) dpsi
        s = c + r * np.sin(psi)
        A, Ma = _segment(r * cp, zc[k, None, None] + s * ct[k, None, None],
                         st[k, None, None])
        wA = w * A
        V[k] += wA.sum(axis=(1, 2))
        Mt[k] += (w * Ma).sum(axis=(1, 2))
        Mn[k] += (wA * s).sum(axis=(1, 2))
    return V, Mt, Mn


def capsule_submerged(L: float, r: float, zc, tilt, n: int = DEFAULT_N_QUAD):
    """Submerged volume and centre of buoyancy of a capsule (dilated segment).

    Parameters
    ----------
    L, r : float
        Half-length of the core segment and sweep radius [m]; ``L >= 0``,
        ``r > 0`` (``L = 0`` is a sphere).  Paper boom log: ``L = 0.1385``,
        ``r = 0.014`` (28 mm x 305 mm overall).
    zc : float or array
        Height of the capsule centre above the water surface ``z = 0`` [m].
    tilt : float or array
        Angle between the capsule axis ``n`` and the vertical [rad]; reduced
        to ``[0, pi/2]`` as for floes (``tilt = pi/2`` is a horizontal log).
        Broadcast with ``zc``.
    n : int
        Gauss-Legendre nodes per sub-interval (9 sub-intervals: 1 on the
        cylinder, 4 on each cap).

    Returns
    -------
    (V_sub, b) : V_sub [m^3] with the broadcast shape; ``b`` [m] with shape
        ``V_sub.shape + (2,)`` holding ``(b_t, b_n)`` in the body frame of the
        module docstring (``b_n`` along the axis, ``b_t`` along the in-plane
        direction pointing most downward).  Scalars in give a float and
        shape (2,).  Where nothing is submerged ``b`` is the limit point, the
        lowest point ``(r sin tilt, -(L + r cos tilt))`` (``(r, 0)`` at
        tilt = pi/2, the lowest line's centre).

    Method
    ------
    Slices normal to the axis (coordinate ``s``) are disks of radius
    ``rho(s) = r`` for ``|s| <= L`` and ``sqrt(r^2 - (|s| - L)^2)`` for
    ``L < |s| <= L + r``; the water plane cuts each along the chord
    ``a = d(s) = (zc + s cos tilt) / sin tilt``, giving the exact circular
    segment area and first moment (as for floes, ``_segment``).  Then

    * cylinder: ``x = d / r`` is linear in ``s``; the pieces outside the
      tangencies ``x = -+1`` are fully wet / dry and integrated exactly, the
      cut piece between them by the cubic-mapped ``n``-point Gauss-Legendre
      rule (integrand ``~ (s - s0)^(3/2)`` at both ends -> analytic);
    * caps: ``s = +-L + r sin(psi)`` (removes the square-root edge of ``rho``
      at the poles), each cap split at the exact tangencies
      ``sin(psi -+ tilt) = -(zc +- L cos tilt) / r`` (at ``|k| > 1`` the
      same formulas give the near-tangency points, also split there) and
      ``s = +-L`` (where ``rho`` is only C^1), then the same mapped rule per
      piece.  At tilt 0 every piece is analytic with plain steps at the
      break points (identity map).

    Pieces that lie entirely in or out of the water (the wet cylinder part,
    a fully wet or dry cap) are done in closed form, so the quadrature runs
    only where the plane cuts a piece (this makes tables ~10x cheaper).

    Order: exponential in ``n`` for generic states.  Measured for the paper
    log, max over 400 random (zc, tilt) states of the error in ``V_sub / V``
    and in the moments ``V_sub b / (V (L + r))`` against ``n = 80``:
    8e-4 (n = 4), 4e-7 (8), 9e-10 (12), 9e-12 (16), 1.2e-13 (20),
    3e-15 (24), round-off (~1e-15) beyond, i.e. ~10^(-0.6 n).  Worst case:
    near-horizontal states whose tangency lies within 1e-8 .. 1e-1 L of a
    cylinder/cap junction ``s = +-L`` just outside a piece (the integrand is
    then near-singular at a piece end) converge algebraically, ~n^-10:
    4e-9 (12), 2e-10 (16), 2e-11 (20), 3.5e-12 (24), 2e-13 (32) over 9000
    such states against n = 160.  The sphere ``L = 0`` (40 random states)
    against the exact tilted cap: 1e-5 (8), 2.4e-9 (12), 1.6e-11 (16),
    2.7e-13 (20), 5e-15 (24).  The default ``n = 20`` is ~1e-13 generic,
    < 3e-11 worst case.
    """
    _check_capsule(float(L), float(r))
    L = float(L)
    r = float(r)
    zc_b, tilt_b = np.broadcast_arrays(np.asarray(zc, dtype=np.float64),
                                       np.asarray(tilt, dtype=np.float64))
    shape = zc_b.shape
    th, flip = _reduce_tilt(tilt_b.ravel())
    z = zc_b.ravel().astype(np.float64)
    P = z.size
    V = np.empty(P)
    Mt = np.empty(P)
    Mn = np.empty(P)
    for i in range(0, P, _CHUNK):
        sl = slice(i, i + _CHUNK)
        V[sl], Mt[sl], Mn[sl] = _capsule_integrate(L, r, z[sl], th[sl], int(n))
    Vtot = capsule_volume(L, r)
    V = np.clip(V, 0.0, Vtot)
    wet = V > 1e-14 * Vtot
    bt0 = r * np.sin(th)
    bn0 = np.where(th >= _HALF_PI, 0.0, -(L + r * np.cos(th)))
    with np.errstate(divide="ignore", invalid="ignore"):
        bt = np.where(wet, Mt / np.where(wet, V, 1.0), bt0)
        bn = np.where(wet, Mn / np.where(wet, V, 1.0), bn0)
    bn = np.where(flip, -bn, bn)
    b = np.stack([bt, bn], axis=-1)
    if shape == ():
        return float(V[0]), b[0]
    return V.reshape(shape), b.reshape(shape + (2,))


@dataclass
class CapsuleTable:
    """Tabulated ``capsule_submerged`` on a uniform (zc, tilt) grid.

    Same attribute names, layout and ``lookup`` as ``BuoyancyTable`` (an
    engine reads only ``zc``, ``tilt``, ``volume``, ``b_t``, ``b_n``).

    Attributes
    ----------
    L, r : float            capsule half-length of the core and radius [m]
    zc : (n_depth,)         uniform centre heights [m], from ``-(L+r) - margin``
                            (fully submerged at any tilt) to ``(L+r) + margin``
    tilt : (n_tilt,)        uniform tilts [rad] on ``[0, pi/2]``
    volume : (n_depth, n_tilt)   submerged volume [m^3]
    b_t, b_n : (n_depth, n_tilt) centre of buoyancy in the body frame [m]
    V_total : float         capsule volume [m^3]
    n_quad, margin          quadrature nodes per piece; grid margin [m]

    Default grid ``CAPSULE_N_DEPTH x CAPSULE_N_TILT = 641 x 361`` (paper
    log: depth step 0.49 mm, tilt step 0.25 deg; builds in ~0.4 s).  The
    tilt step matters most: near horizontal the ends of a long log move by
    ``L dtilt`` per step.  Bilinear ``lookup`` error, measured against the
    direct ``capsule_submerged`` at random off-grid points for the paper log,
    in ``V_sub / V`` and in the moments ``V_sub b / (V (L + r))``:

    * uniform over the table: worst 1.9e-4, 99 % below 3.5e-5;
    * within 0.1 rad of horizontal, ``|zc| < r``: worst 6.6e-4 (at
      ``zc ~ +-r``, a nearly dry / nearly submerged horizontal log, where the
      wet section of the cylinder has a square-root edge), 99 % < 2.7e-4;
    * around flotation (``zc in [-4, 2] mm``, within 0.1 rad of
      horizontal): worst 8.5e-5.

    Tested bounds: 4e-4 (uniform; 99 % < 1e-4), 1.5e-3 (near horizontal),
    2e-4 (flotation).  O(h^2) where V_sub is smooth.
    """

    L: float
    r: float
    zc: np.ndarray
    tilt: np.ndarray
    volume: np.ndarray
    b_t: np.ndarray
    b_n: np.ndarray
    V_total: float
    n_quad: int = DEFAULT_N_QUAD
    margin: float = 0.0
    _zc0: float = field(init=False, repr=False)
    _dzc: float = field(init=False, repr=False)
    _dtilt: float = field(init=False, repr=False)

    # grid validation and the bilinear lookup are shared with BuoyancyTable
    # (identical attribute layout)
    __post_init__ = BuoyancyTable.__post_init__
    shape = BuoyancyTable.shape

    @classmethod
    def build(cls, L: float, r: float, n_depth: int = CAPSULE_N_DEPTH,
              n_tilt: int = CAPSULE_N_TILT, margin: float | None = None,
              n_quad: int = DEFAULT_N_QUAD) -> "CapsuleTable":
        """Tabulate on ``zc in [-(L+r)-margin, (L+r)+margin]`` x ``tilt in [0, pi/2]``.

        ``margin`` [m] defaults to ``0.02 (L + r)``.  The default grid
        (641 x 361) builds in ~0.4 s.
        """
        _check_capsule(L, r)
        R = L + r
        if margin is None:
            margin = 0.02 * R
        if margin < 0:
            raise ValueError("margin must be >= 0")
        zc = np.linspace(-R - margin, R + margin, int(n_depth))
        tilt = np.linspace(0.0, _HALF_PI, int(n_tilt))
        Z, T = np.meshgrid(zc, tilt, indexing="ij")
        V, b = capsule_submerged(L, r, Z, T, n=n_quad)
        return cls(L=float(L), r=float(r), zc=zc, tilt=tilt, volume=V,
                   b_t=b[..., 0], b_n=b[..., 1], V_total=capsule_volume(L, r),
                   n_quad=int(n_quad), margin=float(margin))

    def lookup(self, zc, tilt):
        """Bilinear interpolation: ``(V_sub [m^3], b_t [m], b_n [m])``.

        Vectorised over broadcast ``zc`` [m] and ``tilt`` [rad]; ``tilt`` is
        reduced to ``[0, pi/2]`` (``b_n`` mirrored for tilt in ``(pi/2, pi]``);
        ``zc`` outside the table is clamped to its ends (fully submerged
        below, ``V_sub = V``, ``b = 0``; dry above).  See the class docstring
        for the accuracy of the default grid.
        """
        return BuoyancyTable.lookup(self, zc, tilt)

    def as_arrays(self) -> dict:
        """Dict of contiguous float64 arrays / scalars for an engine.

        Keys: ``zc``, ``tilt``, ``volume``, ``b_t``, ``b_n``, ``zc0``, ``dzc``,
        ``dtilt``, ``V_total``, ``L``, ``r`` (units and indexing as in
        ``BuoyancyTable.as_arrays``).
        """
        return {"zc": self.zc, "tilt": self.tilt, "volume": self.volume,
                "b_t": self.b_t, "b_n": self.b_n, "zc0": self._zc0,
                "dzc": self._dzc, "dtilt": self._dtilt, "V_total": self.V_total,
                "L": self.L, "r": self.r}


def get_capsule_table(L: float, r: float, n_depth: int = CAPSULE_N_DEPTH,
                      n_tilt: int = CAPSULE_N_TILT, margin: float | None = None,
                      n_quad: int = DEFAULT_N_QUAD) -> CapsuleTable:
    """Cached ``CapsuleTable.build``: the same object for the same shape and grid.

    Keyed like ``get_table`` (the exact ``L``, ``r``, margin and the grid
    sizes), in the same in-process cache (``clear_table_cache`` empties both).
    Treat the result as read-only.
    """
    key = ("capsule",) + _key(L, r, n_depth, n_tilt, margin, n_quad)
    tab = _CACHE.get(key)
    if tab is None:
        tab = CapsuleTable.build(L, r, n_depth=n_depth, n_tilt=n_tilt,
                                 margin=margin, n_quad=n_quad)
        _CACHE[key] = tab
    return tab
