"""Scene building, separate from stepping.

A :class:`SceneBuilder` collects bodies, materials and options as numpy
arrays; :meth:`SceneBuilder.build` validates them, freezes them into a
:class:`~ticeboom.engine.scene.SceneData` (the options: ContactParams,
Numerics, WaterParams, from the same module) and allocates the Taichi fields of a
:class:`~ticeboom.engine.solver.Simulation`. SI units throughout.
"""
from __future__ import annotations

import warnings
from dataclasses import replace

import numpy as np

from ..engine.kinds import BodyKind
from ..engine.scene import ContactParams, Numerics, SceneData, WaterParams
from ..engine.shapes import capsule_mass_properties, disk_mass_properties
from ..engine.solver import Simulation
from ..errors import SceneError, StabilityWarning


# the scene options are the engine's (ticeboom.engine.scene), offered here with the builder
__all__ = ["SceneBuilder", "ContactParams", "Numerics", "SceneData", "WaterParams", "stability_limit",
           "dense_pack_warning", "quaternion_from_z", "DENSE_PACK_FACTOR"]

def _as_array(name, value, n, width=None, dtype=float):
    a = np.asarray(value, dtype=dtype)
    shape = (n,) if width is None else (n, width)
    if a.ndim == 0 or (width is not None and a.ndim == 1 and a.shape[0] == width):
        a = np.broadcast_to(a, shape).copy()
    if a.shape != shape:
        raise SceneError(name, f"array of shape {a.shape}", f"expected shape {shape}")
    if not np.all(np.isfinite(a)):
        raise SceneError(name, "non-finite entries", "all entries must be finite")
    return a


def _positive(name, a, allow_zero=False):
    bad = a < 0 if allow_zero else a <= 0
    if np.any(bad):
        v = float(np.asarray(a)[bad].flat[0])
        raise SceneError(name, v, ">= 0 required" if allow_zero else "> 0 required")


class SceneBuilder:
    """Collects a scene, then :meth:`build` makes a :class:`Simulation`.

    Example::

        sb = SceneBuilder(numerics=Numerics(dt=1e-3))
        sb.add_material("ice", density=920.0)
        sb.add_material("wall")
        sb.set_friction("ice", "ice", 0.35, mu_edge=0.9)
        sb.set_friction("ice", "wall", 0.1)
        sb.add_plane((0, 0, 0), (0, 0, 1), "wall", name="bed")
        sb.add_floes(x, R1=0.0625, R2=0.0075, material="ice")
        sim = sb.build()
        sim.advance(1000)
    """

    def __init__(self, contact: ContactParams | None = None, numerics: Numerics | None = None,
                 gravity=(0.0, 0.0, -9.81)):
        self.contact = contact or ContactParams()
        self.numerics = numerics or Numerics()
        self.gravity = np.asarray(gravity, dtype=float)
        self._materials: dict[str, float | None] = {}
        self._friction: dict[tuple[int, int], tuple[float, float]] = {}
        self._bodies: list[dict] = []
        self._segs: list[tuple] = []
        self._planes: list[tuple] = []
        self._domain = None
        self._water = None
        self._tethers: list[tuple] = []

    # -- materials -----------------------------------------------------
    def add_material(self, name: str, density: float | None = None) -> int:
        """A named material; density [kg/m^3] is needed for dynamic bodies."""
        if name in self._materials:
            raise SceneError("material.name", name, "material names must be unique")
        if density is not None and not (np.isfinite(density) and density > 0):
            raise SceneError(f"material[{name}].density", density, "> 0 kg/m^3 required")
        self._materials[name] = density
        return len(self._materials) - 1

    def _mat(self, name: str) -> int:
        if name not in self._materials:
            raise SceneError("material", name, f"one of {sorted(self._materials)}")
        return list(self._materials).index(name)

    def set_friction(self, a: str, b: str, mu: float, mu_edge: float | None = None):
        """Coulomb friction between materials a and b: mu for contacts on a flat
        face, mu_edge (default mu) for rim-to-rim contacts (docs/physics.md, "Edge or flat")."""
        mu_edge = mu if mu_edge is None else mu_edge
        for nm, val in (("mu", mu), ("mu_edge", mu_edge)):
            if not (np.isfinite(val) and val >= 0):
                raise SceneError(f"friction[{a},{b}].{nm}", val, ">= 0 required")
        i, j = self._mat(a), self._mat(b)
        self._friction[(i, j)] = self._friction[(j, i)] = (float(mu), float(mu_edge))

    # -- bodies --------------------------------------------------------
    def add_floes(self, x, R1, R2, material: str = "ice", q=None, v=None, w=None, active=True) -> np.ndarray:
        """Add n floes (dilated disks; R1 = 0 gives spheres) in bulk.

        x: (n, 3) centres [m]; R1, R2: core radius and half-thickness [m]
        (scalars or (n,)); q: (n, 4) orientations (default flat, normal +z);
        v: (n, 3) [m/s]; w: (n, 3) body-frame angular velocity [rad/s];
        active: False (or a boolean (n,) array) keeps floes out of the run
        until Simulation.activate (a feed). Returns the body indices.
        """
        x = np.asarray(x, dtype=float)
        if x.ndim != 2 or x.shape[1] != 3:
            raise SceneError("floes.x", f"array of shape {x.shape}", "expected shape (n, 3)")
        n = len(x)
        x = _as_array("floes.x", x, n, 3)
        R1 = _as_array("floes.R1", R1, n)
        R2 = _as_array("floes.R2", R2, n)
        _positive("floes.R1", R1, allow_zero=True)
        _positive("floes.R2", R2)
        m = self._mat(material)
        rho = self._materials[list(self._materials)[m]]
        if rho is None:
            raise SceneError(f"material[{material}].density", None, "dynamic bodies need a density")
        props = [disk_mass_properties(a, b, rho) for a, b in zip(R1, R2)]
        self._add(BodyKind.DISK, x, R1, R2, m, props, q, v, w, "floes")
        act = np.broadcast_to(np.asarray(active), (n,))
        if act.dtype != bool:
            raise SceneError("floes.active", act.dtype.name, "True, False or a boolean array")
        self._bodies[-1]["active"] = act.astype(np.int32)
        return np.arange(len(self._all_kinds()) - n, len(self._all_kinds()))

    def add_segment(self, center, axis, half_length: float, radius: float, material: str,
                    v=(0, 0, 0), w=(0, 0, 0), mass: float | None = None, roll_locked: bool = False) -> int:
        """A dynamic dilated segment (capsule), e.g. a boom log. axis: direction
        of the core; half_length: half the core length [m]; radius [m];
        mass [kg] overrides density x volume (inertia scaled with it);
        roll_locked: the segment cannot spin about its own axis (a boom log
        held by its cable connections); it can still yaw and pitch."""
        if not half_length >= 0:
            raise SceneError("segment.half_length", half_length, ">= 0 m required")
        if not radius > 0:
            raise SceneError("segment.radius", radius, "> 0 m required")
        axis = np.asarray(axis, dtype=float)
        if not np.linalg.norm(axis) > 0:
            raise SceneError("segment.axis", axis.tolist(), "a non-zero vector")
        m = self._mat(material)
        rho = self._materials[list(self._materials)[m]]
        if rho is None:
            raise SceneError(f"material[{material}].density", None, "dynamic bodies need a density")
        p = capsule_mass_properties(half_length, radius, rho)
        if mass is not None:
            if not mass > 0:
                raise SceneError("segment.mass", mass, "> 0 kg required")
            s = mass / p.mass
            p = replace(p, mass=mass, inertia_axis=p.inertia_axis * s,
                        inertia_transverse=p.inertia_transverse * s)
        q = quaternion_from_z(axis / np.linalg.norm(axis))
        self._add(BodyKind.SEGMENT, np.atleast_2d(center).astype(float), [half_length], [radius], m,
                  [p], q[None], np.atleast_2d(v), np.atleast_2d(w), "segment")
        self._bodies[-1]["roll_lock"] = np.array([int(bool(roll_locked))], np.int32)
        return len(self._all_kinds()) - 1

    def _add(self, kind, x, R1, R2, m, props, q, v, w, what):
        n = len(x)
        q = np.tile([1.0, 0, 0, 0], (n, 1)) if q is None else _as_array(f"{what}.q", q, n, 4)
        qn = np.linalg.norm(q, axis=1)
        if np.any(qn == 0):
            raise SceneError(f"{what}.q", "zero quaternion", "non-zero quaternions")
        self._bodies.append(dict(
            kind=np.full(n, int(kind)), R1=np.asarray(R1, float), R2=np.asarray(R2, float),
            mass=np.array([p.mass for p in props]),
            inertia=np.array([[p.inertia_transverse, p.inertia_transverse, p.inertia_axis] for p in props]),
            material=np.full(n, m), x=x,
            v=np.zeros((n, 3)) if v is None else _as_array(f"{what}.v", v, n, 3),
            q=q / qn[:, None],
            w=np.zeros((n, 3)) if w is None else _as_array(f"{what}.w", w, n, 3),
            active=np.ones(n, np.int32), roll_lock=np.zeros(n, np.int32)))

    def _all_kinds(self):
        return np.concatenate([b["kind"] for b in self._bodies]) if self._bodies else np.zeros(0)

    # -- static bodies ---------------------------------------------------
    def add_static_segment(self, a, b, radius: float, material: str, name: str | None = None) -> str:
        """A fixed dilated segment from a to b (e.g. a wall roughness cylinder)."""
        if not radius > 0:
            raise SceneError("static_segment.radius", radius, "> 0 m required")
        name = name or f"segment{len(self._segs)}"
        self._segs.append((np.asarray(a, float), np.asarray(b, float), float(radius), self._mat(material), name))
        return name

    def add_plane(self, point, normal, material: str, name: str | None = None, active: bool = True,
                  depth: float | None = None) -> str:
        """A fixed plane through point with unit normal pointing to where bodies
        live (walls, bed, barrier). Planes can be switched off during a run.
        depth [m]: a plate, not a half-space: bodies whose core is more than
        depth behind the plane do not feel it (a barrier across a channel with
        a boom downstream of it); default: the whole half-space."""
        if depth is not None and not (np.isfinite(depth) and depth > 0):
            raise SceneError("plane.depth", depth, "> 0 m (or None: the whole half-space)")
        nrm = np.asarray(normal, float)
        if not np.linalg.norm(nrm) > 0:
            raise SceneError("plane.normal", nrm.tolist(), "a non-zero vector")
        name = name or f"plane{len(self._planes)}"
        self._planes.append((np.asarray(point, float), nrm / np.linalg.norm(nrm), self._mat(material), bool(active), name,
                             1e30 if depth is None else float(depth)))
        return name

    def add_tether(self, end_a, end_b, stiffness: float, rest_length: float, damping: float = 0.0,
                   name: str | None = None) -> str:
        """An elastic, tension-only tether (a span-cable link) between two ends.

        An end is a body index (attached at its centre), a pair
        (body index, s) attached at x + s R1 axis (s in [-1, 1]: for a segment
        -1 and +1 are the two ends of its core), or a point (x, y, z) [m]: a
        fixed anchor whose load is reported under `name` (a load cell).
        Force: k max(0, L - rest) + c dL/dt along the tether, never pushing.
        stiffness k [N/m], rest_length [m], damping c [N s/m].
        """
        name = name or f"tether{len(self._tethers)}"
        ends = []
        for key, e in (("a", end_a), ("b", end_b)):
            if isinstance(e, (int, np.integer)):
                ends.append((int(e), 0.0, np.zeros(3)))
            elif len(e) == 2:
                b, frac = e
                if not (isinstance(b, (int, np.integer)) and -1.0 <= float(frac) <= 1.0):
                    raise SceneError(f"tether[{name}].end_{key}", e, "(body index, s) with s in [-1, 1]")
                ends.append((int(b), float(frac), np.zeros(3)))
            elif len(e) == 3:
                p = np.asarray(e, float)
                if not np.all(np.isfinite(p)):
                    raise SceneError(f"tether[{name}].end_{key}", e, "a finite anchor point")
                ends.append((-1, 0.0, p))
            else:
                raise SceneError(f"tether[{name}].end_{key}", e,
                                 "a body index, (body index, s) or an anchor point (x, y, z)")
        if ends[0][0] < 0 and ends[1][0] < 0:
            raise SceneError(f"tether[{name}]", "two anchors", "at least one end on a body")
        for nm, val, ok in (("stiffness", stiffness, stiffness > 0), ("rest_length", rest_length, rest_length >= 0),
                            ("damping", damping, damping >= 0)):
            if not (np.isfinite(val) and ok):
                raise SceneError(f"tether[{name}].{nm}", val, "> 0" if nm == "stiffness" else ">= 0")
        if any(t[-1] == name for t in self._tethers):
            raise SceneError("tether.name", name, "tether names must be unique")
        self._tethers.append((ends, float(stiffness), float(damping), float(rest_length), name))
        return name

    def set_water(self, cd: float, vw: float, width: float, x_range, dx: float = 1.0, rho: float = 1000.0,
                  area: str = "section", buoyancy: bool = True, drag_point: str = "centre",
                  length_scale: float = 1.0, cover_fraction: float = 1.0,
                  drag_scheme: str = "explicit") -> WaterParams:
        """Add water: buoyancy, the streamwise drag of Eq. 4 over sections of
        length dx in x_range, and the drags of Eq. 5 (see WaterParams)."""
        for nm, val, ok, allowed in (
                ("water.cd", cd, cd >= 0, ">= 0"), ("water.width", width, width > 0, "> 0 m"),
                ("water.dx", dx, dx > 0, "> 0 m"), ("water.rho", rho, rho > 0, "> 0 kg/m^3"),
                ("water.vw", vw, np.isfinite(vw), "a finite speed in m/s"),
                ("water.length_scale", length_scale, length_scale > 0, "> 0"),
                ("water.cover_fraction", cover_fraction, 0 < cover_fraction <= 1, "a fraction in (0, 1]")):
            if not (np.isfinite(val) and ok):
                raise SceneError(nm, val, allowed)
        x0, x1 = (float(v) for v in x_range)
        if not x1 > x0:
            raise SceneError("water.x_range", (x0, x1), "x1 > x0")
        if area not in ("section", "covered"):
            raise SceneError("water.area", area, "'section' or 'covered'")
        if drag_point not in ("centre", "underside"):
            raise SceneError("water.drag_point", drag_point, "'centre' or 'underside'")
        if drag_scheme not in ("explicit", "implicit"):
            raise SceneError("water.drag_scheme", drag_scheme, "'explicit' or 'implicit'")
        self._water = WaterParams(float(cd), float(vw), float(width), (x0, x1), float(dx), float(rho), area,
                                  float(cover_fraction), bool(buoyancy), drag_point, float(length_scale),
                                  drag_scheme)
        return self._water

    def set_domain(self, lo, hi):
        """Box covered by the broad-phase grid [m]. Bodies outside still work
        (clamped to edge cells) but cost more. Default: the bodies' box + 10 %."""
        lo, hi = np.asarray(lo, float), np.asarray(hi, float)
        if not np.all(hi > lo):
            raise SceneError("domain", (lo.tolist(), hi.tolist()), "hi > lo in every axis")
        self._domain = (lo, hi)

    # -- freeze ------------------------------------------------------------
    def freeze(self) -> SceneData:
        """Validate and return the frozen scene."""
        if not self._bodies:
            raise SceneError("bodies", 0, "at least one dynamic body")
        B = {k: np.concatenate([b[k] for b in self._bodies]) for k in self._bodies[0]}
        num, con = self.numerics, self.contact
        if not num.face_angle >= 0:
            raise SceneError("numerics.face_angle", num.face_angle, ">= 0 rad required")
        for nm in ("dt", "skin", "max_speed", "max_overlap"):
            if not getattr(num, nm) > 0:
                raise SceneError(f"numerics.{nm}", getattr(num, nm), "> 0 required")
        if not (np.isfinite(num.reuse_distance) and 0.0 <= num.reuse_distance <= 0.1 * num.skin):
            raise SceneError("numerics.reuse_distance", num.reuse_distance,
                             f"0 (off) to 0.1 x skin = {0.1 * num.skin:.3g} m")
        for nm in ("sphere_orientation", "energy_bookkeeping"):
            if getattr(num, nm) is not True and getattr(num, nm) is not False:
                raise SceneError(f"numerics.{nm}", getattr(num, nm), "True or False")
        if not num.sphere_orientation and not (np.all(B["kind"] == 0) and np.all(B["R1"] == 0.0)):
            raise SceneError("numerics.sphere_orientation", False,
                             "True unless every body is a sphere (R1 = 0): a disk's or capsule's "
                             "orientation enters its contacts")
        for nm in ("kn", "kt_ratio"):
            if not getattr(con, nm) > 0:
                raise SceneError(f"contact.{nm}", getattr(con, nm), "> 0 required")
        if not con.eta >= 0:
            raise SceneError("contact.eta", con.eta, ">= 0 kg/s required")
        dt_lim = stability_limit(B["mass"], B["R1"], B["inertia"], con.kn)
        if num.dt > dt_lim and num.check_stability:
            raise SceneError("numerics.dt", num.dt,
                             f"at most the stability limit {dt_lim:.3g} s for these bodies and k_n")
        if num.dt > DENSE_PACK_FACTOR * dt_lim and num.check_stability:
            warnings.warn(dense_pack_warning(num.dt, dt_lim), StabilityWarning, stacklevel=3)
        for ends, k, c, rest, tname in self._tethers:
            for b, frac, _ in ends:
                if b >= 0 and b < len(B["mass"]):
                    m_eff = 1.0 / (1.0 / B["mass"][b] + (frac * B["R1"][b]) ** 2 / B["inertia"][b, 0])
                    lim = 2.0 * np.sqrt(m_eff / k)
                    if num.dt > lim and num.check_stability:
                        raise SceneError(f"tether[{tname}].stiffness", k,
                                         f"at most {m_eff * (2 / num.dt) ** 2:.4g} N/m for dt = {num.dt} s "
                                         f"(stability limit 2 sqrt(m_eff/k) = {lim:.3g} s)")
        nm_ = len(self._materials)
        mu_f = np.zeros((nm_, nm_))
        mu_e = np.zeros((nm_, nm_))
        dyn = set(B["material"].tolist())
        stat = {s[3] for s in self._segs} | {p[2] for p in self._planes}
        names = list(self._materials)
        need = {(a, b) for a in dyn for b in dyn} | {(a, b) for a in dyn for b in stat}
        for (a, b) in sorted(need):
            if (a, b) not in self._friction:
                raise SceneError(f"friction[{names[a]},{names[b]}]", None,
                                 "set with SceneBuilder.set_friction (these materials can touch)")
        for (a, b), (f, e) in self._friction.items():
            mu_f[a, b], mu_e[a, b] = f, e
        if self._domain is None:
            rho = B["R1"] + B["R2"]
            lo = (B["x"] - rho[:, None]).min(0)
            hi = (B["x"] + rho[:, None]).max(0)
            pad = 0.1 * (hi - lo) + 2 * rho.max()
            dlo, dhi = lo - pad, hi + pad
        else:
            dlo, dhi = self._domain
        S, P, T = self._segs, self._planes, self._tethers
        z3 = np.zeros((0, 3))
        nb = len(B["kind"])
        for ends, *_, tname in T:
            for b, _, _ in ends:
                if b >= nb:
                    raise SceneError(f"tether[{tname}] body", b, f"a body index < {nb}")
        return SceneData(
            kind=B["kind"].astype(np.int32), R1=B["R1"], R2=B["R2"], mass=B["mass"], inertia=B["inertia"],
            material=B["material"].astype(np.int32), x=B["x"], v=B["v"], q=B["q"], w=B["w"],
            seg_a=np.array([s[0] for s in S]) if S else z3, seg_b=np.array([s[1] for s in S]) if S else z3,
            seg_radius=np.array([s[2] for s in S]), seg_material=np.array([s[3] for s in S], np.int32),
            plane_point=np.array([p[0] for p in P]) if P else z3,
            plane_normal=np.array([p[1] for p in P]) if P else z3,
            plane_material=np.array([p[2] for p in P], np.int32),
            plane_active=np.array([p[3] for p in P], np.int32),
            plane_depth=np.array([p[5] for p in P]),
            static_names=[p[4] for p in P] + [s[4] for s in S]
            + [t[-1] for t in T if any(e[0] < 0 for e in t[0])],
            material_names=names, mu_flat=mu_f, mu_edge=mu_e, gravity=self.gravity,
            contact=con, numerics=num, domain_lo=np.asarray(dlo, float), domain_hi=np.asarray(dhi, float),
            water=self._water, active=B["active"].astype(np.int32), roll_lock=B["roll_lock"].astype(np.int32),
            tether_body=np.array([[e[0] for e in t[0]] for t in T], np.int32).reshape(-1, 2),
            tether_s=np.array([[e[1] for e in t[0]] for t in T], float).reshape(-1, 2),
            tether_anchor=np.array([[e[2] for e in t[0]] for t in T], float).reshape(-1, 2, 3),
            tether_k=np.array([t[1] for t in T], float), tether_c=np.array([t[2] for t in T], float),
            tether_rest=np.array([t[3] for t in T], float), tether_names=[t[-1] for t in T])

    def build(self):
        """Validate, allocate the device fields (or reuse released ones of
        the same layout: Simulation.create) and return a Simulation."""
        return Simulation.create(self.freeze())


# Largest stable dt measured for a dense two-layer floe pack (ticeboom stability,
# docs/results/stability.json): 0.168 of stability_limit; loose floating ice
# stands more (the short flume runs at 2 ms, 0.27 of it, docs/results/pareto.md).
DENSE_PACK_FACTOR = 0.16


def dense_pack_warning(dt: float, dt_lim: float) -> str:
    return (f"numerics.dt = {dt:.3g} s is above {DENSE_PACK_FACTOR} x the stability estimate {dt_lim:.3g} s "
            f"= {DENSE_PACK_FACTOR * dt_lim:.3g} s, the largest dt a dense two-layer floe pack was measured to "
            f"stand (docs/performance.md); loose floating ice stands more, and the energy guard stops a run "
            f"that goes unstable")


def stability_limit(mass, R1, inertia, kn) -> float:
    """Smallest 2 sqrt(m_eff / k_n) over the bodies [s]: m_eff = m for a
    centre-line contact and 1/(1/m + R1^2/I_transverse) for a force at the rim
    of a flat floe (docs/physics.md, "Motion")."""
    m = np.asarray(mass)
    it = np.asarray(inertia)[:, 0]
    m_rim = 1.0 / (1.0 / m + np.asarray(R1) ** 2 / it)
    return float(2.0 * np.sqrt(np.minimum(m, m_rim).min() / kn))


def quaternion_from_z(axis) -> np.ndarray:
    """Unit quaternion turning body +z onto the unit vector axis."""
    z = np.array([0.0, 0.0, 1.0])
    a = np.asarray(axis, float)
    c = float(np.dot(z, a))
    if c < -1 + 1e-12:
        return np.array([0.0, 1.0, 0.0, 0.0])
    v = np.cross(z, a)
    q = np.array([1.0 + c, *v])
    return q / np.linalg.norm(q)
