"""Measurements on a flume state: cover extent, probed thickness, and the
floes that cross the boom line (under or over the logs).

Pure numpy on arrays of floe centres, normals and shapes, so they work the
same on a live Simulation and on snapshots read back from run.h5. Floes
may differ in size: every shape argument takes one value for all floes or
one per floe.
"""
from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class CoverExtent:
    """The ice cover: the contiguous run of dense bins upstream of its head.
    edge_x: upstream end [m]; head_x: downstream end [m]; length_m = head - edge."""
    edge_x: float
    head_x: float

    @property
    def length_m(self) -> float:
        return max(0.0, self.head_x - self.edge_x)


PROBE_DIAMETER = 0.03      # m: the paper's probes ("a 30-mm diameter probe")
COVER_BIN = 0.25           # m: bin length of the cover extent at length_scale 1 (it scales with it)


def planar_area(rho) -> float:
    """Summed planar area pi rho^2 [m^2] of floes of bounding radii rho (k,)
    [m]. Floes of one size: their count times pi rho^2, as for one radius."""
    rho = np.asarray(rho, float)
    if len(rho) and np.all(rho == rho[0]):
        return len(rho) * math.pi * rho[0] ** 2
    return float(np.sum(math.pi * rho ** 2))


def cover_extent(x: np.ndarray, rho, width: float, bin_m: float = COVER_BIN, dense: float = 0.5,
                 loose: float = 0.3) -> CoverExtent:
    """Cover extent from floe centres x (k, 3) of floes of bounding radius
    rho [m] (one for all, or (k,): one each) in a channel of width [m]:
    bins of bin_m along x, each floe counted with its planar area
    pi rho^2 in the bin of its centre; the head is the downstream end (the
    floes' rims) of the most downstream bin whose planar area fraction is
    >= dense; the cover runs upstream through bins with a fraction >= loose
    (one looser bin is bridged). Empty: both NaN."""
    if len(x) == 0:
        return CoverExtent(float("nan"), float("nan"))
    xs = x[:, 0]
    r = np.broadcast_to(np.asarray(rho, float), xs.shape)
    lo = np.floor(xs.min() / bin_m) * bin_m
    nb = int(np.ceil((xs.max() - lo) / bin_m)) + 1
    idx = np.clip(((xs - lo) / bin_m).astype(int), 0, nb - 1)
    if np.all(r == r[0]):                       # one size: the count times one floe's area
        frac = np.bincount(idx, minlength=nb) * np.pi * r[0] ** 2 / (width * bin_m)
    else:
        frac = np.bincount(idx, weights=np.pi * r ** 2, minlength=nb) / (width * bin_m)
    dense_bins = np.flatnonzero(frac >= dense)
    if len(dense_bins) == 0:
        return CoverExtent(float("nan"), float("nan"))
    k = dense_bins[-1]
    head = float((xs + r)[idx == k].max())
    while k - 1 >= 0 and (frac[k - 1] >= loose or (k - 2 >= 0 and frac[k - 2] >= loose)):
        k -= 1
    edge = float((xs - r)[idx == k].min()) if np.any(idx == k) else lo + k * bin_m
    return CoverExtent(edge, head)


def boom_side(x: np.ndarray, logs: np.ndarray, width: float, anchor_x: float) -> tuple[np.ndarray, np.ndarray]:
    """For floe centres x (k, 3): which side of the boom line each is on
    (-1 upstream, +1 downstream) and the height of the boom's axis at its y
    [m]. The boom line runs through the log centres `logs` (n, 3), sorted by
    y, and the anchors (anchor_x, 0) and (anchor_x, width) at the walls;
    the axis height at the walls is that of the end logs."""
    o = np.argsort(logs[:, 1])
    ys = np.concatenate([[0.0], logs[o, 1], [width]])
    xs = np.concatenate([[anchor_x], logs[o, 0], [anchor_x]])
    zs = np.concatenate([[logs[o[0], 2]], logs[o, 2], [logs[o[-1], 2]]])
    side = np.where(x[:, 0] > np.interp(x[:, 1], ys, xs), 1, -1).astype(np.int8)
    return side, np.interp(x[:, 1], ys, zs)


def boom_crossings(before: np.ndarray, side: np.ndarray, z: np.ndarray, z_axis: np.ndarray) -> tuple[np.ndarray,
                                                                                                    np.ndarray]:
    """Floes that went from upstream (before = -1) to downstream (side = +1)
    of the boom line since the last look, split into (under, over): under
    when the floe's centre z is below the boom's axis height there."""
    crossed = (before == -1) & (side == 1)
    return crossed & (z < z_axis), crossed & (z >= z_axis)


def _candidate_pairs(x: np.ndarray, pts: np.ndarray, reach: float) -> tuple[np.ndarray, np.ndarray]:
    """(point, floe) index pairs whose horizontal distance between the point
    and the floe's centre is below reach [m]."""
    order = np.argsort(x[:, 0])
    xs = x[order, 0]
    lo = np.searchsorted(xs, pts[:, 0] - reach)
    hi = np.searchsorted(xs, pts[:, 0] + reach)
    pi_list, fk_list = [], []
    for p in range(len(pts)):
        cand = order[lo[p]:hi[p]]
        cand = cand[np.hypot(x[cand, 0] - pts[p, 0], x[cand, 1] - pts[p, 1]) < reach]
        pi_list.append(np.full(len(cand), p))
        fk_list.append(cand)
    if not pi_list:
        return np.zeros(0, int), np.zeros(0, int)
    return np.concatenate(pi_list), np.concatenate(fk_list)


def _golden_max(f, lo: np.ndarray, hi: np.ndarray, iters: int) -> np.ndarray:
    """Argmax on [lo, hi] (arrays, one interval per element) of a unimodal
    elementwise f, by golden-section search: iters steps, each keeping the
    part of the interval that holds the better of its two inner points
    lo + (1 - r) (hi - lo) and lo + r (hi - lo), r = 0.618..., and reusing
    the other one's value as the next step's."""
    r = 0.5 * (np.sqrt(5.0) - 1.0)
    f1, f2 = f(hi - r * (hi - lo)), f(lo + r * (hi - lo))
    for _ in range(iters):
        left = f1 >= f2                           # a maximum lies in [lo, lo + r (hi - lo)]
        span = r * (hi - lo)
        lo, hi = np.where(left, lo, hi - span), np.where(left, lo + span, hi)
        kept = np.where(left, f1, f2)
        new = f(np.where(left, hi - r * (hi - lo), lo + r * (hi - lo)))
        f1, f2 = np.where(left, new, kept), np.where(left, kept, new)
    return np.where(f1 >= f2, hi - r * (hi - lo), lo + r * (hi - lo))


def probe_thickness(x: np.ndarray, normal: np.ndarray, R1, R2, points: np.ndarray,
                    probe_radius: float = 0.5 * PROBE_DIAMETER, iters: int = 32) -> np.ndarray:
    """Layer thickness [m] at horizontal points (p, 2) [m] of floes with
    centres x (k, 3) [m] and unit normals (k, 3), as the paper measured it:
    "a 30-mm diameter probe lowered from above and one raised from beneath"
    until they contacted the upper and lower surfaces of the ice. Each probe
    is a flat-ended vertical rod of radius probe_radius [m] whose axis
    passes through the point; it stops at first contact, so the upper rod
    stops at z_top, the highest point of the ice within the rod's footprint
    column {q : |q_xy - p| <= probe_radius}, the lower one at z_bot, the
    lowest such point. The thickness is z_top - z_bot (>= 0); NaN where no
    floe meets the column.

    A floe is its core disk D (radius R1 [m], centre c, normal n) dilated
    by a ball of radius R2 [m] (thickness 2 R2); R1 and R2 are one value
    for all floes or (k,) arrays, one per floe. A point s of D contributes
    the ball of radius R2 about it; the highest point of that ball within
    the column is s_z + sqrt(R2^2 - e(s)^2), with e(s) = max(0, |s_xy - p| -
    probe_radius) the horizontal distance from s to the footprint, where
    e(s) <= R2 (elsewhere the ball misses the column). So for one floe

        z_top = max over s in D of g(s),  g(s) = s_z + sqrt(R2^2 - e(s)^2),

    and z_bot = min over s in D of s_z - sqrt(R2^2 - e(s)^2) (z flipped).
    e is convex (|s_xy - p| is), so R2^2 - e^2 and its square root are
    concave on the feasible set e <= R2 (a convex set), and g (s_z is
    linear) is concave there: its maximum is unique up to plateaus at the
    maximum. It is found by nested golden-section searches in the core
    disk's coordinates s = c + a u + b w (u horizontal in the disk's
    plane, w = n x u, a^2 + b^2 <= R1^2): over b on the chord at each a,
    over a outside (the best value over b is concave in a), each to
    2 R1 0.618^iters (iters = 32: 3e-8 m). n and -n give the same disk.
    Off the feasible set the searched function is -2 (R1 + R2) - e(s),
    below every feasible value and falling away from it, so the searches
    also find a column that only grazes a rim (a thin but positive
    reading). Each floe's top is also evaluated at the point its bottom
    search found and the other way round, so its z_top >= z_bot (both hold
    at one point s), whatever the searches' error. Over several floes
    z_top is the highest of the floes' tops and z_bot the lowest of their
    bottoms; a floe whose centre lies R1 + R2 + probe_radius or more away
    horizontally cannot reach the column.
    """
    x = np.asarray(x, float).reshape(-1, 3)
    n = np.asarray(normal, float).reshape(-1, 3)
    pts = np.asarray(points, float).reshape(-1, 2)
    out = np.full(len(pts), np.nan)
    if len(x) == 0 or len(pts) == 0:
        return out
    R1 = np.broadcast_to(np.asarray(R1, float), (len(x),))
    R2 = np.broadcast_to(np.asarray(R2, float), (len(x),))
    pi, fk = _candidate_pairs(x, pts, float((R1 + R2).max()) + probe_radius)
    if len(pi) == 0:
        return out
    R1, R2 = np.tile(R1[fk], 2), np.tile(R2[fk], 2)        # per (point, floe) pair, for both searches
    c = x[fk]
    nn = n[fk] / np.linalg.norm(n[fk], axis=1)[:, None]
    # the core disk's frame: u horizontal (any horizontal unit vector for a flat disk), w = n x u
    h = np.hypot(nn[:, 0], nn[:, 1])
    flat = h < 1e-12
    hs = np.where(flat, 1.0, h)
    u = np.stack([np.where(flat, 1.0, -nn[:, 1] / hs), np.where(flat, 0.0, nn[:, 0] / hs), np.zeros(len(h))], 1)
    w = np.cross(nn, u)
    # the top search (sign +1) and the bottom search (sign -1) side by side
    sgn = np.r_[np.ones(len(pi)), -np.ones(len(pi))]
    dx = np.tile(c[:, 0] - pts[pi, 0], 2)                   # the floe's centre from the rod's axis
    dy = np.tile(c[:, 1] - pts[pi, 1], 2)
    ux, uy = np.tile(u[:, 0], 2), np.tile(u[:, 1], 2)
    wx, wy, wz = np.tile(w[:, 0], 2), np.tile(w[:, 1], 2), sgn * np.tile(w[:, 2], 2)
    below = -2.0 * (R1 + R2)

    def G(a, b):
        """sign (s_z - c_z) + sqrt(R2^2 - e^2) [m] where the ball about s meets the column, else below - e;
        e(s) = max(0, |s_xy - p| - probe_radius), the horizontal distance from s to the footprint."""
        X, Y = dx + a * ux + b * wx, dy + a * uy + b * wy
        e = np.maximum(np.sqrt(X * X + Y * Y) - probe_radius, 0.0)
        return np.where(e <= R2, b * wz + np.sqrt(np.maximum(R2 * R2 - e * e, 0.0)), below - e), e

    def best_b(a):
        """The best b on the chord of the core disk at each a."""
        half = np.sqrt(np.maximum(R1 * R1 - a * a, 0.0))
        return _golden_max(lambda b: G(a, b)[0], -half, half, iters)

    a = _golden_max(lambda a: G(a, best_b(a))[0], -R1, R1, iters)
    b = best_b(a)
    # each search's value at both its own point and the other search's point
    m = len(pi)
    a2, b2 = np.r_[a[m:], a[:m]], np.r_[b[m:], b[:m]]
    (v1, e1), (v2, e2) = G(a, b), G(a2, b2)
    v = np.maximum(v1, v2)
    hit = (e1[:m] <= R2[:m]) | (e2[:m] <= R2[:m])
    top = np.where(hit, c[:, 2] + v[:m], -np.inf)
    bot = np.where(hit, c[:, 2] - v[m:], np.inf)
    t_max = np.full(len(pts), -np.inf)
    b_min = np.full(len(pts), np.inf)
    np.maximum.at(t_max, pi, top)
    np.minimum.at(b_min, pi, bot)
    ok = np.isfinite(t_max)
    out[ok] = t_max[ok] - b_min[ok]
    return out


def probe_points(extent: CoverExtent, width: float, count: int, rng, probe_radius: float = 0.015) -> np.ndarray:
    """count random (x, y) points [m] over the cover, clear of the walls."""
    if count == 0 or not np.isfinite(extent.edge_x):
        return np.zeros((0, 2))
    return np.c_[rng.uniform(extent.edge_x, extent.head_x, count),
                 rng.uniform(probe_radius, width - probe_radius, count)]


PROFILE_SPACING = 1.22     # m: the experiments' thickness stations ("at 1.22 m intervals"), at length_scale 1
PROFILE_ACROSS = 5         # probes across the width at each station


def area_fraction(x: np.ndarray, rho, extent: CoverExtent, width: float) -> float:
    """Planar area pi rho^2 of the floes whose centres lie in the cover,
    over the cover's plan area length x width [-] (above 1 where floes
    overlap in plan: a rafted or rubbled cover); NaN without a cover."""
    if not extent.length_m > 0:
        return float("nan")
    r = np.broadcast_to(np.asarray(rho, float), x[:, 0].shape)
    return planar_area(r[_inside(x, extent)]) / (extent.length_m * width)


def _inside(x: np.ndarray, extent: CoverExtent) -> np.ndarray:
    """Floes whose centres x (k, 3) [m] lie in the cover (none without one)."""
    return (x[:, 0] >= extent.edge_x) & (x[:, 0] <= extent.head_x)


def profile_points(extent: CoverExtent, width: float, spacing: float = PROFILE_SPACING,
                   across: int = PROFILE_ACROSS) -> tuple[np.ndarray, np.ndarray]:
    """Stations every `spacing` [m] upstream from the cover's head, at
    head - spacing (k + 1/2) while inside the cover, and at each `across`
    points evenly across the width, (j + 1/2) width / across: the stations'
    x (s,) [m] and the points (s * across, 2) [m], station by station."""
    if not extent.length_m >= spacing:
        return np.zeros(0), np.zeros((0, 2))
    xs = extent.head_x - spacing * (np.arange(int(extent.length_m / spacing)) + 0.5)
    ys = (np.arange(across) + 0.5) * width / across
    return xs, np.c_[np.repeat(xs, across), np.tile(ys, len(xs))]


def cover_report(x: np.ndarray, normal: np.ndarray, R1, R2, extent: CoverExtent, width: float,
                 spacing: float = PROFILE_SPACING, across: int = PROFILE_ACROSS,
                 probe_radius: float = 0.5 * PROBE_DIAMETER) -> dict:
    """The cover as the experiments measured it at rest: floes with their
    centres in it, its area fraction (area_fraction) and its thickness
    profile, the mean of the probes (probe_thickness) across the width at
    stations every `spacing` [m] from its head (profile_points); a station
    where no probe met ice reads NaN. Floes of centres x (k, 3) [m], unit
    normals (k, 3), core radius R1 and half thickness R2 [m] (one value or
    one per floe)."""
    xs, pts = profile_points(extent, width, spacing, across)
    th = probe_thickness(x, normal, R1, R2, pts, probe_radius).reshape(len(xs), across)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)      # a station without ice: NaN
        H = np.nanmean(th, axis=1)
    return dict(floes=int(_inside(x, extent).sum()),
                area_fraction=area_fraction(x, np.asarray(R1, float) + np.asarray(R2, float), extent, width),
                profile_x_m=[float(v) for v in xs], profile_H_m=[float(v) for v in H])
