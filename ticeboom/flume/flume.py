"""The CRREL flume scene (docs/physics.md, "The CRREL flume"; paper Figs. 1-3).

Builds, from a :class:`~ticeboom.flume.scenefile.Case`, a SceneBuilder with

* the channel: side walls (planes y = 0, y = w), the bed (z = -depth), an
  inlet wall at x = 0, the temporary barrier (a plane that can be switched
  off) and, for rough walls, vertical roughness cylinders of the floe
  diameter centred on the wall planes every 1.5 d, from the bed to a little
  above the surface (none next to the boom, where the logs swing);
* the boom: floating logs (capsules) on an arc with the given downstream
  sag, joined end to end by elastic, tension-only cable links and anchored
  at both walls through load cells (the tether anchors `anchor_left`,
  `anchor_right`); the links' rest lengths are their lengths as placed, so
  the boom starts slack and unloaded;
* the floe pool: `ice.max_floes` floes, waiting (inactive) for the feed,
  each of a shape class of the scene's size distribution (ticeboom.model.floesizes,
  drawn in a seeded order); with `feed.start = "prefill"` a loose hexagonal
  layer behind the barrier is active from the start;
* water sections of `water.section_length` (1 m) over the whole channel, one
  boundary at `water.section_origin` (Eq. 4).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..engine.buoyancy_tables import draft_capsule_horizontal, draft_flat
from ..engine.kinds import EdgeRule, RotationScheme
from ..errors import SceneError
from ..model.builder import ContactParams, Numerics, SceneBuilder
from ..model.floesizes import FloeSizes, floe_sizes
from ..model.materials import RHO_ICE, RHO_WATER, Friction, add_paper_materials
from .scaling import froude
from .scenefile import Case

# the scene's fixed lengths [m] and speeds [m/s] at length_scale 1 (they scale with it: froude)
PLATE_DEPTH = 0.05         # the inlet's and the barrier's plates (SceneBuilder.add_plane depth)
BOOM_CLEARANCE = 0.05      # no roughness cylinder this close upstream of the boom's anchors
SPEED_GUARD = 50.0         # Numerics.max_speed
POOL_X = -1.0              # where waiting floes wait, upstream of the inlet
PREFILL_GAP = 1e-3         # prefill floes this far clear of the barrier and the walls


@dataclass
class FlumeLayout:
    """What the run driver needs to know about the built scene."""
    floes: np.ndarray              # body indices of the floe pool
    boom: np.ndarray               # body indices of the logs
    prefilled: int                 # floes active at the start
    wall_names: list[str]          # side walls and roughness cylinders (F_wall)
    anchor_names: list[str]        # load cells of the boom (F_boom)
    R1: np.ndarray                 # (pool,) core radius of each floe of the pool [m]
    R2: np.ndarray                 # (pool,) half-thickness [m]
    zc_floe: np.ndarray            # (pool,) floating centre height of each floe, flat [m]
    sizes: FloeSizes               # the shape classes
    size_class: np.ndarray         # (pool,) each floe's class (an index into sizes)
    boom_apex_x: float             # downstream-most point of the boom at rest [m]
    boom_z_rest: float             # height of the logs' axes floating at rest [m] (boom heave is from here)
    link_rest: np.ndarray          # rest lengths of the cable links [m]


def boom_arc(width: float, boom_x: float, sag: float, n: int = 20001):
    """Points (x, y) of the parabolic boom line x = boom_x + sag (1 - (2y/w - 1)^2)
    and their arc length from y = 0."""
    y = np.linspace(0.0, width, n)
    x = boom_x + sag * (1.0 - (2.0 * y / width - 1.0) ** 2)
    s = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(x), np.diff(y)))])
    return x, y, s


def boom_layout(case: Case):
    """Core end points of each log on the arc, in order from the left wall,
    and the anchor points. Raises SceneError if the logs do not fit."""
    ch, b = case.channel, case.boom
    r = 0.5 * b.segment_diameter
    half = 0.5 * b.segment_length - r            # core half-length of a capsule log
    if half <= 0:
        raise SceneError("boom.segment_length", b.segment_length, f"> segment_diameter = {b.segment_diameter}")
    x, y, s = boom_arc(ch.width, ch.boom_x, b.sag)
    total = s[-1]
    gap_total = total - b.segments * b.segment_length - 2 * b.end_link
    if gap_total < 0:
        lo, hi = 0.0, 2.0 * ch.width
        need = b.segments * b.segment_length + 2 * b.end_link
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if boom_arc(ch.width, ch.boom_x, mid, 2001)[2][-1] < need else (lo, mid)
        raise SceneError("boom.sag", b.sag, f">= {hi:.4f} m: the logs and end links must fit on the arc")
    gap = gap_total / max(b.segments - 1, 1)
    at = lambda d: np.array([np.interp(d, s, x), np.interp(d, s, y)])  # noqa: E731
    ends = []
    pos = b.end_link
    for _ in range(b.segments):
        ends.append((at(pos + r), at(pos + b.segment_length - r)))
        pos += b.segment_length + gap
    return ends, half, r, (at(0.0), at(total))


def build_flume(case: Case) -> tuple[SceneBuilder, FlumeLayout]:
    """SceneBuilder and layout of a flume case (validated Case)."""
    ch, wat, ice, bm, fd = case.channel, case.water, case.ice, case.boom, case.feed
    rng = np.random.default_rng(case.seed)
    num = Numerics(dt=case.numerics.dt, skin=case.numerics.skin, max_neighbours=case.numerics.max_neighbours,
                   max_static_neighbours=case.numerics.max_static_neighbours, check_stability=case.numerics.check_dt,
                   rotation=RotationScheme[case.numerics.rotation.upper()],
                   reuse_distance=case.numerics.reuse_distance,
                   max_speed=froude(SPEED_GUARD, "speed", case.length_scale))
    ct = case.contact
    sb = SceneBuilder(contact=ContactParams(kn=ct.kn, eta=ct.eta, kt_ratio=ct.kt_ratio,
                                            edge_rule=EdgeRule[case.friction.edge_rule.upper()]), numerics=num)
    ls = case.length_scale
    fr = case.friction
    add_paper_materials(sb, Friction(ice_flat=fr.ice_flat, ice_edge=fr.ice_edge, boom=fr.boom,
                                     wall=case.wall_friction), boom_density=bm.density)
    w, L, depth = ch.width, ch.length, ch.depth
    sizes = floe_sizes(ice, case.length_scale)
    size_class = sizes.draw_classes(ice.max_floes, case.seed)
    zc_class = np.array([draft_flat(a, b, RHO_ICE, RHO_WATER) for a, b in zip(sizes.R1, sizes.R2)])
    R1, R2, zc = sizes.R1[size_class], sizes.R2[size_class], zc_class[size_class]
    # channel
    walls = [sb.add_plane((0, 0, 0), (0, 1, 0), "wall", name="wall_left"),
             sb.add_plane((0, w, 0), (0, -1, 0), "wall", name="wall_right")]
    sb.add_plane((0, 0, -depth), (0, 0, 1), "bed", name="bed")
    sb.add_plane((0, 0, 0), (1, 0, 0), "barrier", name="inlet", depth=PLATE_DEPTH * ls)
    sb.add_plane((case.barrier_x, 0, 0), (-1, 0, 0), "barrier", name="barrier", depth=PLATE_DEPTH * ls)
    _, _, _, anchors = boom_layout(case)
    apex = ch.boom_x + bm.sag
    if ch.walls == "rough":
        rc = 0.5 * ch.cylinder_diameter
        k = 0
        for xc in np.arange(0.5 * ch.cylinder_spacing, L, ch.cylinder_spacing):
            if ch.boom_x - 2 * rc - BOOM_CLEARANCE * ls < xc < apex + 2 * rc:
                continue                          # leave the boom's swing free
            for side, yc in (("L", 0.0), ("R", w)):
                walls.append(sb.add_static_segment((xc, yc, -depth), (xc, yc, ch.cylinder_top), rc, "wall",
                                                   name=f"cyl_{side}{k}"))
            k += 1
    # boom
    ends, half, r, (a0, a1) = boom_layout(case)
    zb = draft_capsule_horizontal(half, r, bm.density, RHO_WATER)
    boom = []
    pts = [np.array([a0[0], a0[1], zb])]
    for p, q in ends:
        c = np.array([0.5 * (p[0] + q[0]), 0.5 * (p[1] + q[1]), zb])
        axis = np.array([q[0] - p[0], q[1] - p[1], 0.0])
        axis /= np.linalg.norm(axis)
        boom.append(sb.add_segment(c, axis, half, r, "boom", roll_locked=True))
        pts += [c - half * axis, c + half * axis]          # the core ends, where the cable attaches
    pts.append(np.array([a1[0], a1[1], zb]))
    rest = []
    tether_ends = [tuple(pts[0])] + [e for b_ in boom for e in ((b_, -1.0), (b_, 1.0))] + [tuple(pts[-1])]
    for k in range(len(boom) + 1):
        a, b = tether_ends[2 * k], tether_ends[2 * k + 1]
        lr = float(np.linalg.norm(pts[2 * k + 1] - pts[2 * k]))
        name = "anchor_left" if k == 0 else "anchor_right" if k == len(boom) else f"link{k}"
        sb.add_tether(a, b, bm.cable_stiffness, lr, bm.cable_damping, name=name)
        rest.append(lr)
    # floes: the prefill layer (active), then the waiting pool
    pre = np.zeros((0, 2))
    if fd.start == "prefill":
        pre = prefill_positions(case, float((sizes.R1 + sizes.R2).max()), rng)
    n_pool = ice.max_floes
    if len(pre) > n_pool:
        raise SceneError("ice.max_floes", n_pool, f">= the {len(pre)} floes of the prefill layer")
    x = np.c_[np.full(n_pool, POOL_X * ls), np.full(n_pool, 0.5 * w), zc]    # waiting floes: never touched until fed
    x[:len(pre), :2] = pre
    active = np.arange(n_pool) < len(pre)
    floes = sb.add_floes(x, R1, R2, "ice", active=active)
    sb.set_water(cd=wat.cd1, vw=0.0, width=w, x_range=(section_start(wat), L), dx=wat.section_length, area=wat.area,
                 cover_fraction=wat.cover_fraction, drag_point=wat.drag_point, length_scale=case.length_scale,
                 drag_scheme=wat.drag_scheme)
    sb.set_domain((-0.3 * ls, -0.1 * ls, -depth - 0.02 * ls), (L + 0.5 * ls, w + 0.1 * ls, 0.2 * ls))
    layout = FlumeLayout(floes=floes, boom=np.array(boom), prefilled=len(pre), wall_names=walls,
                         anchor_names=["anchor_left", "anchor_right"], R1=R1, R2=R2, zc_floe=zc,
                         sizes=sizes, size_class=size_class,
                         boom_apex_x=apex, boom_z_rest=float(zb), link_rest=np.array(rest))
    return sb, layout


def prefill_positions(case: Case, rho: float, rng) -> np.ndarray:
    """A loose hexagonal single layer from the barrier upstream to the
    Phase 1 target: floe centres (k, 2) (x, y) [m], jittered by the case
    seed, for floes of bounding radius rho [m] at most (the largest)."""
    ch, fd = case.channel, case.feed
    p = fd.prefill_spacing
    m = wall_margin(case)
    jit = 0.25 * (p - 2 * rho)
    rows = []
    gap = PREFILL_GAP * case.length_scale
    xr = case.barrier_x - rho - jit - gap
    k = 0
    while xr > max(case.cover_target_x, fd.x + 2 * rho):
        off = 0.5 * p * (k % 2)
        ys = np.arange(m + rho + jit + gap + off, ch.width - m - rho - jit - gap, p)
        rows.append(np.c_[np.full(len(ys), xr), ys])
        xr -= p * np.sqrt(3) / 2
        k += 1
    xy = np.concatenate(rows) if rows else np.zeros((0, 2))
    xy += rng.uniform(-jit, jit, xy.shape)
    return xy


def section_start(water) -> float:
    """Upstream end x0 [m] of the first Eq. 4 section: the sections of
    water.section_length tile the channel from x0 <= 0 so that one boundary
    lies at water.section_origin (0: the sections start at the inlet)."""
    dx, x_b = water.section_length, water.section_origin
    return float(x_b - dx * np.ceil(x_b / dx)) if x_b > 0 else 0.0


def wall_margin(case: Case) -> float:
    """How far the walls reach into the channel [m]: the roughness cylinders' radius, or 0."""
    return 0.5 * case.channel.cylinder_diameter if case.channel.walls == "rough" else 0.0


FEED_JITTER = 0.004        # m: fed floes' entry positions jittered by this much along x


def random_entries(rng, near: np.ndarray, x0: float, y_lo, y_hi, pitch: float, quota: int, tries: int = 4,
                   jitter: float = FEED_JITTER, near_radius=None, radius=None) -> np.ndarray:
    """Up to quota entry points (k, 2) [m] on the line x = x0 (jittered by
    jitter [m]), at lateral positions drawn uniformly from [y_lo, y_hi] and kept
    where they are more than pitch from every point of near (m, 2) and from
    those kept before (random sequential addition, tries * quota draws).

    Floes of unequal sizes: radius (quota,) the bounding radii [m] of the floes to place, in order (the
    k-th point kept is floe k's), near_radius (m,) those of near; floe k's point must then be more than
    radius[k] + r + pitch from a floe of radius r (pitch: the gap); y_lo, y_hi may be (quota,) arrays."""
    n = tries * quota
    xs = x0 + rng.uniform(-jitter, jitter, n)
    u = rng.random(n)                              # y = y_lo + (y_hi - y_lo) u: rng.uniform's own rule
    y_lo, y_hi = np.broadcast_to(y_lo, (quota,)), np.broadcast_to(y_hi, (quota,))
    r = np.zeros(quota) if radius is None else np.asarray(radius, float)
    rn = np.zeros(len(near)) if near_radius is None else np.asarray(near_radius, float)
    kept = []
    for i in range(n):
        k = len(kept)
        if k == quota:
            break
        p = np.array([xs[i], y_lo[k] + (y_hi[k] - y_lo[k]) * u[i]])
        if len(near) and np.any(np.hypot(near[:, 0] - p[0], near[:, 1] - p[1]) <= (r[k] + rn) + pitch):
            continue
        if kept and np.any(np.hypot(*(np.array(kept) - p).T) <= (r[k] + r[:k]) + pitch):
            continue
        kept.append(p)
    return np.array(kept).reshape(-1, 2)
