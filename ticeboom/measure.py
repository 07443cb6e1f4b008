"""Measurements on a flume state: cover extent, probed thickness, and the
floes that cross the boom line (under or over the logs).

Pure numpy on arrays of floe centres, normals and shapes, so they work the
same on a live Simulation and on snapshots read back from run.h5.
"""
from __future__ import annotations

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


def cover_extent(x: np.ndarray, rho: float, width: float, bin_m: float = 0.25, dense: float = 0.5,
                 loose: float = 0.3) -> CoverExtent:
    """Cover extent from floe centres x (k, 3) of floes of bounding radius
    rho [m] in a channel of width [m]: bins of bin_m along x; the head is
    the downstream end of the most downstream bin whose planar area
    fraction is >= dense; the cover runs upstream through bins with a
    fraction >= loose (one looser bin is bridged). Empty: both NaN."""
    if len(x) == 0:
        return CoverExtent(float("nan"), float("nan"))
    xs = x[:, 0]
    lo = np.floor(xs.min() / bin_m) * bin_m
    nb = int(np.ceil((xs.max() - lo) / bin_m)) + 1
    idx = np.clip(((xs - lo) / bin_m).astype(int), 0, nb - 1)
    frac = np.bincount(idx, minlength=nb) * np.pi * rho ** 2 / (width * bin_m)
    dense_bins = np.flatnonzero(frac >= dense)
    if len(dense_bins) == 0:
        return CoverExtent(float("nan"), float("nan"))
    k = dense_bins[-1]
    head = float(xs[idx == k].max() + rho)
    while k - 1 >= 0 and (frac[k - 1] >= loose or (k - 2 >= 0 and frac[k - 2] >= loose)):
        k -= 1
    edge = float(xs[idx == k].min() - rho) if np.any(idx == k) else lo + k * bin_m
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


def probe_thickness(x: np.ndarray, normal: np.ndarray, R1: float, R2: float, points: np.ndarray,
                    probe_radius: float = 0.015, iters: int = 60) -> np.ndarray:
    """Layer thickness [m] at points (p, 2) by two probes (paper: "a 30-mm
    diameter probe lowered from above and raised from beneath"): a probe
    with a round tip of probe_radius comes down (up) the vertical line until
    it first touches a floe; the thickness is the distance between the two
    probe tips. NaN where no floe lies under the probe.

    A probe tip (a sphere) at height z touches floe k when the distance from
    its centre to the floe's core disk is R2 + probe_radius; that distance
    is convex along the vertical line, so the touching set is an interval:
    found by a ternary search for its minimum and bisections for its ends.
    """
    x = np.asarray(x, float)
    n = np.asarray(normal, float)
    pts = np.asarray(points, float)
    out = np.full(len(pts), np.nan)
    if len(x) == 0 or len(pts) == 0:
        return out
    reach = R1 + R2 + probe_radius
    # candidate (point, floe) pairs: horizontal distance within reach
    order = np.argsort(x[:, 0])
    xs = x[order, 0]
    pi_list, fk_list = [], []
    lo = np.searchsorted(xs, pts[:, 0] - reach)
    hi = np.searchsorted(xs, pts[:, 0] + reach)
    for p in range(len(pts)):
        cand = order[lo[p]:hi[p]]
        d = np.hypot(x[cand, 0] - pts[p, 0], x[cand, 1] - pts[p, 1])
        cand = cand[d < reach]
        pi_list.append(np.full(len(cand), p))
        fk_list.append(cand)
    pi = np.concatenate(pi_list)
    fk = np.concatenate(fk_list)
    if len(pi) == 0:
        return out
    c = x[fk]
    nn = n[fk]
    px, py = pts[pi, 0], pts[pi, 1]
    r = R2 + probe_radius

    def dist(z):
        d = np.stack([px - c[:, 0], py - c[:, 1], z - c[:, 2]], 1)
        dn = np.sum(d * nn, 1)
        inplane = d - dn[:, None] * nn
        rr = np.linalg.norm(inplane, axis=1)
        out_r = np.maximum(rr - R1, 0.0)
        return np.hypot(dn, out_r)

    a = c[:, 2] - reach
    b = c[:, 2] + reach
    for _ in range(iters):                        # ternary search for the closest height
        m1 = a + (b - a) / 3
        m2 = b - (b - a) / 3
        left = dist(m1) < dist(m2)
        b = np.where(left, m2, b)
        a = np.where(left, a, m1)
    zmin = 0.5 * (a + b)
    hit = dist(zmin) <= r
    top_lo, top_hi = zmin.copy(), c[:, 2] + reach
    bot_lo, bot_hi = c[:, 2] - reach, zmin.copy()
    for _ in range(iters):                        # bisect the ends of the touching interval
        mt = 0.5 * (top_lo + top_hi)
        inside = dist(mt) <= r
        top_lo = np.where(inside, mt, top_lo)
        top_hi = np.where(inside, top_hi, mt)
        mb = 0.5 * (bot_lo + bot_hi)
        inside = dist(mb) <= r
        bot_hi = np.where(inside, mb, bot_hi)
        bot_lo = np.where(inside, bot_lo, mb)
    top = np.where(hit, top_lo - probe_radius, -np.inf)     # lowest point of the upper probe
    bot = np.where(hit, bot_hi + probe_radius, np.inf)      # highest point of the lower probe
    t_max = np.full(len(pts), -np.inf)
    b_min = np.full(len(pts), np.inf)
    np.maximum.at(t_max, pi, top)
    np.minimum.at(b_min, pi, bot)
    ok = np.isfinite(t_max) & np.isfinite(b_min)
    out[ok] = t_max[ok] - b_min[ok]
    return out


def probe_points(extent: CoverExtent, width: float, count: int, rng, probe_radius: float = 0.015) -> np.ndarray:
    """count random (x, y) points [m] over the cover, clear of the walls."""
    if count == 0 or not np.isfinite(extent.edge_x):
        return np.zeros((0, 2))
    return np.c_[rng.uniform(extent.edge_x, extent.head_x, count),
                 rng.uniform(probe_radius, width - probe_radius, count)]
