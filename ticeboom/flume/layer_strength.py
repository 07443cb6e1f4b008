"""Strength of a single layer of floes: at what load per width it rafts.

A strip of channel (width W, walls of friction mu_w), holding a jittered
hexagonal single layer of the paper's floes over a length Lc upstream of a
barrier, is pushed onto the barrier by the streamwise drag of Eq. 4. At rest
the load per width carried to the barrier is about f = tau Lc (frictionless
walls), with tau = 1/2 Cd rho_w Vw^2 the under-ice shear. A run of `seconds`
reports how many floes left the layer's floating height by more than 4 mm
(rafted on top or dived under), the probed thickness H (docs/physics.md,
"Measurements") and the layer's final length.

The floes are the paper's (d = 140 mm, h = 15 mm) or those of an `[ice]`
table (`ice`: the scene file's keys, e.g. distribution = "crrel_model_ice";
ticeboom.model.floesizes), each drawn from the size stream of the seed.
Floes of one diameter lie in hexagonal rows of the prefill pitch; floes of
several diameters in rows across the strip, each row as deep as its largest
floe.

Each floe starts at the floating height of its flat shape; `tilt` [rad] gives
each floe a random initial tilt (normal deviation N(0, tilt) about a random
horizontal axis) and `heave` [m] a random initial height offset N(0, heave),
seeded: how strong the layer is against a given disturbance. Used to find
what starts a raft (docs/mechanisms.md, "What starts a raft").
"""
from __future__ import annotations

import time
from dataclasses import asdict, dataclass

import numpy as np

from ..engine.buoyancy_tables import draft_flat
from ..model.builder import ContactParams, Numerics, SceneBuilder
from ..model.floesizes import FloeSizes, check_ice
from .scenefile import Feed, Water, case_from_dict
from ..engine.kinds import EdgeRule
from ..model.materials import PAPER_R1, PAPER_R2, RHO_ICE, RHO_WATER, Friction, add_paper_materials
from .measure import probe_thickness

OFF_LAYER = 0.004          # m: a floe this far off the floating height has left the layer


@dataclass(frozen=True)
class StrengthCase:
    """One layer-strength run. Lengths [m], speeds [m/s], time [s], angles [rad]."""
    vw: float                       # water speed of Eq. 4
    cd: float = 0.035               # drag coefficient (Table 4, rough 0.053 phase 1)
    width: float = 1.0              # strip width
    length: float = 4.0             # layer length Lc
    wall_friction: float = 0.0      # mu_w of the strip's walls and barrier
    edge_rule: str = ContactParams.edge_rule.name.lower()
    ice_edge: float = Friction.ice_edge   # mu_e (Table 3)
    ice_flat: float = Friction.ice_flat   # mu_s (Table 3)
    kt_ratio: float = ContactParams.kt_ratio  # k_t / k_n (Table 3)
    drag_point: str = Water.drag_point     # the scene files' default
    tilt: float = 0.0
    heave: float = 0.0
    seconds: float = 30.0
    dt: float = Numerics.dt
    seed: int = 1
    ice: tuple = ()                 # ((key, value), ...) of an [ice] table (default: the paper's floes)

    def sizes(self) -> FloeSizes:
        """The floes' shape classes, the `ice` keys validated as a scene
        file's [ice] table (SceneError naming ice.KEY, its value and what is allowed)."""
        ice = case_from_dict({"name": "strip", "channel": {}, "water": {}, "ice": dict(self.ice)}).ice
        return check_ice(ice)

    @property
    def tau(self) -> float:
        """Under-ice shear 1/2 Cd rho_w Vw^2 [Pa]."""
        return 0.5 * self.cd * RHO_WATER * self.vw ** 2

    @property
    def load_per_width(self) -> float:
        """tau Lc [N/m]: the load per width at the barrier with frictionless walls."""
        return self.tau * self.length


@dataclass(frozen=True)
class StrengthResult:
    case: StrengthCase
    floes: int
    off_layer: int                  # floes more than OFF_LAYER off the floating height
    above: int                      # ... of them above it (rafted on top)
    below: int                      # ... below it (dived under)
    max_tilt: float                 # largest angle of a normal from vertical [rad]
    H: float                        # probed thickness [m]
    final_length: float             # layer length at the end [m]
    energy_balance_error: float
    wall_time: float                # [s]
    off_layer_diameters: tuple = ()  # (d [m], floes of that diameter off the layer), by diameter

    def as_dict(self) -> dict:
        d = asdict(self)
        d["case"]["tau_Pa"] = self.case.tau
        d["case"]["load_per_width_N_m"] = self.case.load_per_width
        return d


def layer_positions(case: StrengthCase, rng, rho: float = PAPER_R1 + PAPER_R2) -> np.ndarray:
    """Floe centres (n, 2) [m] of floes of radius rho: hexagonal rows of the
    prefill pitch (146 mm for the paper's floes, in proportion for others)
    upstream of the barrier at x = Lc + 0.5, jittered by a quarter of the gap."""
    pitch = Feed.prefill_spacing * rho / (PAPER_R1 + PAPER_R2)
    jit = 0.25 * (pitch - 2 * rho)
    xb = case.length + 0.5
    rows, xr, k = [], xb - rho - jit - 1e-3, 0
    while xr > xb - case.length:
        ys = np.arange(rho + jit + 1e-3 + 0.5 * pitch * (k % 2), case.width - rho - jit - 1e-3, pitch)
        rows.append(np.c_[np.full(len(ys), xr), ys])
        xr -= pitch * np.sqrt(3) / 2
        k += 1
    xy = np.concatenate(rows)
    return xy + rng.uniform(-jit, jit, xy.shape)


def mixed_positions(case: StrengthCase, rho_of_class: np.ndarray, classes: np.ndarray, rng):
    """Centres (n, 2) [m] and classes (n,) of floes of several radii: the
    drawn classes sorted by size fill rows across the strip (each floe 2 mm
    clear of the last, each row as deep as its largest floe), the rows in a
    random order from the barrier upstream until the layer is Lc long,
    jittered by 1 mm."""
    gap, jit = 2e-3, 1e-3
    xb = case.length + 0.5
    order = classes[np.argsort(-rho_of_class[classes], kind="stable")]
    rows, row, y = [], [], gap
    for c in order:
        r = rho_of_class[c]
        if y + 2 * r + gap > case.width:
            rows.append(row)
            row, y = [], gap
        row.append((y + r, r, c))
        y += 2 * r + gap
    out, cls, x_front = [], [], xb - gap
    for k in rng.permutation(len(rows)):
        depth = 2 * max(r for _, r, _ in rows[k])
        if x_front - depth < xb - case.length:
            continue
        for yc, r, c in rows[k]:
            out.append((x_front - r, yc)), cls.append(c)
        x_front -= depth + gap
    xy = np.array(out) + rng.uniform(-jit, jit, (len(out), 2))
    return xy, np.array(cls, int)


def run_strength(case: StrengthCase) -> StrengthResult:
    """Build the strip, run it for case.seconds and measure the layer
    (Taichi must be initialised: ticeboom.init)."""
    rng = np.random.default_rng(case.seed)
    fs = case.sizes()
    xb = case.length + 0.5
    rho = fs.R1 + fs.R2
    if np.ptp(rho) == 0.0:                    # one diameter (thicknesses may differ): hexagonal rows
        xy = layer_positions(case, rng, rho[0])
        cls = fs.draw_classes(len(xy), case.seed)
    else:
        n_max = int(np.ceil(2 * case.width * case.length / (np.pi * np.mean(rho) ** 2)))
        xy, cls = mixed_positions(case, rho, fs.draw_classes(n_max, case.seed), rng)
    R1, R2 = fs.R1[cls], fs.R2[cls]
    zc = np.array([draft_flat(a, b, RHO_ICE, RHO_WATER) for a, b in zip(fs.R1, fs.R2)])[cls]
    sb = SceneBuilder(contact=ContactParams(edge_rule=EdgeRule[case.edge_rule.upper()], kt_ratio=case.kt_ratio),
                      numerics=Numerics(dt=case.dt))
    add_paper_materials(sb, Friction(ice_flat=case.ice_flat, ice_edge=case.ice_edge, wall=case.wall_friction,
                                     barrier=case.wall_friction))
    sb.set_water(cd=case.cd, vw=case.vw, width=case.width, x_range=(0.0, xb + 0.5), drag_point=case.drag_point)
    sb.add_plane((0, 0, 0), (0, 1, 0), "wall", name="wall_left")
    sb.add_plane((0, case.width, 0), (0, -1, 0), "wall", name="wall_right")
    sb.add_plane((0, 0, -0.18), (0, 0, 1), "bed", name="bed")
    sb.add_plane((xb, 0, 0), (-1, 0, 0), "barrier", name="barrier", depth=0.05)
    n = len(xy)
    z = zc + case.heave * rng.standard_normal(n)
    ang = case.tilt * rng.standard_normal(n)
    phi = rng.uniform(0.0, 2 * np.pi, n)
    q = np.c_[np.cos(ang / 2), np.sin(ang / 2) * np.cos(phi), np.sin(ang / 2) * np.sin(phi), np.zeros(n)]
    sb.add_floes(np.c_[xy, z], R1, R2, q=q)
    sim = sb.build()
    t0 = time.perf_counter()
    sim.advance(int(round(case.seconds / case.dt)), loads=False)
    wall = time.perf_counter() - t0
    s = sim.state()
    dz = s["x"][:, 2] - zc
    pts = np.c_[rng.uniform(xb - 0.9 * case.length, xb - 0.1, 500), rng.uniform(0.02, case.width - 0.02, 500)]
    H = probe_thickness(s["x"], s["normal"], R1, R2, pts)
    d_off, k_off = np.unique(np.round(2 * (R1 + R2)[np.abs(dz) > OFF_LAYER], 6), return_counts=True)
    return StrengthResult(case=case, floes=n, off_layer=int((np.abs(dz) > OFF_LAYER).sum()),
                          above=int((dz > OFF_LAYER).sum()), below=int((dz < -OFF_LAYER).sum()),
                          max_tilt=float(np.arccos(np.clip(np.abs(s["normal"][:, 2]), 0, 1)).max()),
                          H=float(np.nanmean(H)), final_length=float(np.ptp(s["x"][:, 0]) + 2 * np.max(R1 + R2)),
                          energy_balance_error=float(sim.energy().balance_error), wall_time=wall,
                          off_layer_diameters=tuple((float(a), int(b)) for a, b in zip(d_off, k_off)))
