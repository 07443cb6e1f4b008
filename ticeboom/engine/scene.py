"""The engine's input: a frozen, validated scene (SceneData) and the
options it is built with (ContactParams, Numerics, WaterParams). SI units
throughout. ticeboom.model.builder.SceneBuilder makes them.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .kinds import EdgeRule, RotationScheme


@dataclass(frozen=True)
class ContactParams:
    """Contact law of Eqs. 1-3 (Table 3 defaults).

    kn: normal stiffness [N/m]; eta: normal viscosity [kg/s];
    kt_ratio: k_t / k_n [-]; edge_rule: when mu_edge applies (EdgeRule).
    """
    kn: float = 2000.0
    eta: float = 5.15
    kt_ratio: float = 0.6
    edge_rule: EdgeRule = EdgeRule.BOTH


@dataclass(frozen=True)
class Numerics:
    """Numerical options.

    dt: time step [s]; skin: Verlet-list skin [m] (lists are rebuilt when a
    body's surface may have moved skin/2); face_angle: angle [rad] between
    two faces below which a contact is blended towards a face contact at the
    lens centre (0: the paper's pure closest point, lens centre only when
    exactly parallel);
    max_neighbours: pair slots per body; max_static_neighbours: static
    segments per body; rotation: RotationScheme; max_speed: instability
    guard [m/s]; max_overlap: instability guard on an overlap, as a fraction
    of the two dilation radii (1: the cores touch; default 0.9, so intersecting cores always trip it) [-]; load_chunk: steps of static-body loads buffered on device;
    check_stability: refuse dt above the stability limit at build (False only to stress-test the guards).
    reuse_distance: resting-pair shortcut [m] (0: off). A disk-disk pair
    that is not a face contact keeps the closest points of its last
    narrow-phase evaluation, carried rigidly with both bodies, while the
    pose of one body relative to the other has moved no core point by more
    than this (offset change plus rim chord of the relative rotation, seen
    from the first body's frame) since then; the carried points are
    feasible, so the gap is over-estimated by at most about
    reuse_distance^2 / R1 (the distance is stationary at the closest
    points). Floes at rest in a jam, or a jam creeping as a block, then
    skip the rim search.
    sphere_orientation: integrate the orientation quaternion of a scene
    whose bodies are all spheres (R1 = 0). A sphere's orientation enters no
    force (its inertia is isotropic and its contacts, buoyancy and drag do
    not depend on it), so False keeps q at its initial value, as LAMMPS' fix
    nve/sphere does, and skips the quaternion update; the angular velocity
    is then that of the initial body frame. Must stay True where any body
    is a disk with R1 > 0 or a capsule.
    energy_bookkeeping: record the energy dissipated by the dashpots,
    Coulomb slip and tether dampers and the work of the water drag, per body
    and step (Simulation.energy's damping, slip, drag_work and
    balance_error). False compiles that out of stage 1, which changes no
    force and no trajectory (the same state bit for bit) and saved 7-10 %
    of a settled 4,000-sphere step on one thread (docs/performance.md);
    energy() then reports those terms, the balance error and its residual
    as NaN (the stored terms are still computed). A flume run always keeps it (its energy guard reads
    the balance).
    """
    dt: float = 1e-3
    skin: float = 4e-3
    face_angle: float = 0.01
    max_neighbours: int = 32
    max_static_neighbours: int = 8
    rotation: RotationScheme = RotationScheme.WALTON_BRAUN
    max_speed: float = 50.0
    max_overlap: float = 0.9
    load_chunk: int = 1000
    check_stability: bool = True
    reuse_distance: float = 0.0
    sphere_orientation: bool = True
    energy_bookkeeping: bool = True


@dataclass(frozen=True)
class WaterParams:
    """Water (docs/physics.md, "Water"). Surface at z = 0, water below.

    cd: drag coefficient Cd [-]; vw: water speed V_w [m/s] along +x;
    width: channel width w [m] (section area w dx of Eq. 4); x_range:
    (x0, x1) [m] covered by drag sections; dx: section length [m];
    rho: water density [kg/m^3]; area: "section" (paper: w dx) or
    "covered" (the visible floes' planar areas over cover_fraction, capped
    at w dx); cover_fraction: the share of a covered section's area its
    visible floes' planar areas fill [-] (docs/physics.md, "Water");
    buoyancy: apply buoyancy from look-up tables; drag_point: where a
    floe's share of Eq. 4 acts: "centre" (no moment) or "underside" (the
    under-ice shear acts on the floe's lower face, R2 below the centre
    along the normal, and carries the moment r x F); drag_scheme: how a
    floe's Eq. 4 share follows the section's mean velocity, which it takes
    from the previous step: "explicit" (as taken) or "implicit" (linearised
    in the floe's own x-velocity and solved with its velocity update, so that
    a floe alone in its section is stable at any dt; docs/physics.md,
    "Water"); length_scale: the
    scene's Froude length ratio (ticeboom.flume.scaling): the section sums'
    fixed point (water.FIX per m/s and per m^2 at 1) is divided by
    length_scale^(1/2) and length_scale^2, so that a Froude-scaled scene
    sums the same integers.
    """
    cd: float
    vw: float
    width: float
    x_range: tuple
    dx: float = 1.0
    rho: float = 1000.0
    area: str = "section"
    cover_fraction: float = 1.0
    buoyancy: bool = True
    drag_point: str = "centre"
    length_scale: float = 1.0
    drag_scheme: str = "explicit"


@dataclass
class SceneData:
    """Frozen, validated scene: what never changes plus the initial state."""
    # dynamic bodies, shape (n,) or (n, k)
    kind: np.ndarray
    R1: np.ndarray
    R2: np.ndarray
    mass: np.ndarray
    inertia: np.ndarray        # (n, 3) principal, body frame [kg m^2]
    material: np.ndarray
    x: np.ndarray              # (n, 3) [m]
    v: np.ndarray              # (n, 3) [m/s]
    q: np.ndarray              # (n, 4) unit quaternion (w, x, y, z)
    w: np.ndarray              # (n, 3) angular velocity, body frame [rad/s]
    # static bodies
    seg_a: np.ndarray          # (s, 3)
    seg_b: np.ndarray
    seg_radius: np.ndarray
    seg_material: np.ndarray
    plane_point: np.ndarray    # (p, 3)
    plane_normal: np.ndarray   # (p, 3) unit, pointing to the side bodies live on
    plane_material: np.ndarray
    plane_active: np.ndarray
    plane_depth: np.ndarray    # (p,) [m] bodies deeper than this behind the plane do not feel it
    static_names: list[str]    # planes first, then segments, then tether anchors
    # materials and options
    material_names: list[str]
    mu_flat: np.ndarray        # (nm, nm)
    mu_edge: np.ndarray
    gravity: np.ndarray
    contact: ContactParams
    numerics: Numerics
    domain_lo: np.ndarray
    domain_hi: np.ndarray
    water: WaterParams | None = None
    active: np.ndarray | None = None     # (n,) 1: in the run, 0: waiting (a feed) or removed
    roll_lock: np.ndarray | None = None  # (n,) 1: no spin about the body axis (boom logs)
    # elastic tension-only tethers (a span cable), shape (t, 2, ...): end k is
    # body tether_body[t, k] at fraction tether_s[t, k] of its core half-length
    # along its axis, or (tether_body = -1) the fixed anchor tether_anchor[t, k]
    tether_body: np.ndarray | None = None
    tether_s: np.ndarray | None = None
    tether_anchor: np.ndarray | None = None
    tether_k: np.ndarray | None = None       # stiffness [N/m]
    tether_c: np.ndarray | None = None       # damping [N s/m]
    tether_rest: np.ndarray | None = None    # rest length [m]
    tether_names: list[str] | None = None

    @property
    def n_bodies(self) -> int:
        return len(self.kind)
