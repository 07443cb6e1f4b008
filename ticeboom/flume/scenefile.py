"""Scene files: the CRREL flume cases as readable TOML, validated on load.

A scene file has a few top-level keys (name, description, seed,
length_scale) and one
table per part of the case. A file must state `name`, `[channel]` and
`[water]` (REQUIRED); every other key has a default (the paper's value
where the paper gives one), so a file only states what differs. Unknown
tables or keys, wrong types and values out of range raise SceneError
naming the file, the key, the value and what is allowed. SI units.

    name = "crrel_rough_q043"
    seed = 1
    length_scale = 1.0      # Froude length ratio to the CRREL model (ticeboom.flume.scaling)
    [channel]   length, width, depth, boom_x, barrier_upstream, cover_upstream,
                walls ("rough" | "smooth"), cylinder_spacing, cylinder_diameter, cylinder_top
    [water]     cd1, vw1, cd2, vw2, area ("section" | "covered"), cover_fraction, section_length, section_origin,
                drag_point ("centre" | "underside"), drag_scheme ("explicit" | "implicit")
    [ice]       diameter, thickness, max_floes, distribution ("uniform" | "quantiles" | "sizes" |
                "crrel_model_ice" | "missouri_river"), d15, d50, d85, thickness_cv, classes,
                thickness_classes, sizes, weights (ticeboom.model.floesizes)
    [friction]  ice_flat, ice_edge, boom, wall (default: 1.0 rough, 0.1 smooth)
    [contact]   kn, eta, kt_ratio
    [boom]      segments, segment_length, segment_diameter, density, sag, end_link,
                cable_stiffness, cable_damping
    [feed]      start ("feed" | "prefill"), rate, x, interval, prefill_spacing, lateral ("random" | "lanes")
    [run]       phase1_max, phase2_max, rest_speed, rest_hold, average, fail_fraction, settle
    [numerics]  dt, skin, max_neighbours, max_static_neighbours, threads, energy_tolerance, check_dt, rotation, reuse_distance
    [output]    series_interval, snapshot_interval, probes, probe_diameter, checkpoint_interval
"""
from __future__ import annotations

import dataclasses
import json
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from ..errors import SceneError
from ..model.floesizes import DISTRIBUTIONS, check_ice
from ..engine.scene import ContactParams, Numerics, WaterParams
from ..model.materials import BOOM_DENSITY, PAPER_R1, PAPER_R2, Friction
from .measure import PROBE_DIAMETER

PAPER_DIAMETER = 2 * (PAPER_R1 + PAPER_R2)   # m, d = 140 mm (Table 3)
PAPER_THICKNESS = 2 * PAPER_R2              # m, h = 15 mm (Table 3)


@dataclass(frozen=True)
class Channel:
    """The flume (Table 3; docs/physics.md, "The CRREL flume") [m]."""
    length: float = 36.6
    width: float = 1.95
    depth: float = 0.173
    boom_x: float = 26.7                  # anchors of the boom (x* = 13.7)
    barrier_upstream: float = 6.7         # temporary barrier, upstream of the boom
    cover_upstream: float = 24.0          # Phase 1 ends when the cover reaches this far upstream of the boom
    walls: str = "rough"
    cylinder_spacing: float = 0.21        # 1.5 d
    cylinder_diameter: float = PAPER_DIAMETER  # the floe diameter
    cylinder_top: float = 0.05            # above the water surface


@dataclass(frozen=True)
class Water:
    """Drag coefficients [-] and water speeds [m/s] of Table 4, per phase."""
    cd1: float = 0.039
    vw1: float = 0.141
    cd2: float = 0.053
    vw2: float = 0.153
    area: str = "section"
    cover_fraction: float = 1.0           # with area = "covered": the visible floes' share of a covered section
    section_length: float = WaterParams.dx
    section_origin: float = 0.0           # m, x of one section boundary (0: sections from the inlet;
                                          # a scene file's "apex": channel.boom_x + boom.sag, APEX)
    drag_point: str = "underside"         # where a floe's Eq. 4 share acts (docs/physics.md, "Water")
    drag_scheme: str = "explicit"         # how the share follows the section's velocity (docs/physics.md, "Water")


@dataclass(frozen=True)
class Ice:
    """Floes: disk-shaped, d = 140 mm, h = 15 mm (Table 3) [m], or a size
    distribution (ticeboom.model.floesizes; d15, d50, d85 = 0: not set)."""
    diameter: float = PAPER_DIAMETER
    thickness: float = PAPER_THICKNESS    # with "quantiles": the mean thickness
    max_floes: int = 6000                 # size of the floe pool (the feed draws from it)
    distribution: str = "uniform"
    d15: float = 0.0                      # m, diameter quantiles ("quantiles")
    d50: float = 0.0
    d85: float = 0.0
    thickness_cv: float = 0.05            # coefficient of variation of the thickness ("quantiles") [-]
    classes: int = 8                      # diameter classes
    thickness_classes: int = 2            # thickness classes (shape classes: classes x thickness_classes)
    sizes: tuple = ()                     # [[d, h], ...] [m] ("sizes")
    weights: tuple = ()                   # a probability weight per row of sizes (none: equal)


@dataclass(frozen=True)
class FrictionTable:
    """Coulomb coefficients [-] (Table 3). wall < 0: 1.0 rough, 0.1 smooth.

    edge_rule: when ice_edge applies to an ice/ice contact: "both" (both
    closest points on a rim, the code default) or "either" (a rim of either
    floe: edge-on-face contacts, the rafting ones, get ice_edge too).
    """
    ice_flat: float = Friction.ice_flat
    ice_edge: float = Friction.ice_edge
    boom: float = Friction.boom
    wall: float = -1.0
    edge_rule: str = ContactParams.edge_rule.name.lower()


@dataclass(frozen=True)
class Contact:
    """Contact law of Eqs. 1-3 (Table 3): kn [N/m], eta [kg/s], kt_ratio = k_t / k_n [-]."""
    kn: float = ContactParams.kn
    eta: float = ContactParams.eta
    kt_ratio: float = ContactParams.kt_ratio


@dataclass(frozen=True)
class Boom:
    """Seven floating wooden logs on a tension-only span cable."""
    segments: int = 7
    segment_length: float = 0.305         # m
    segment_diameter: float = 0.028       # m
    density: float = BOOM_DENSITY         # kg/m^3 (materials.BOOM_DENSITY: a wooden dowel, docs/physics.md)
    sag: float = 0.43                     # m, downstream, at rest (logs 1 cm apart: about 0.43)
    end_link: float = 0.02                # m, cable from the anchor to the first log
    cable_stiffness: float = 4000.0       # N/m per link
    cable_damping: float = 5.0            # N s/m per link


@dataclass(frozen=True)
class Feed:
    """How ice enters. feed: floes enter at x at water speed (the paper);
    prefill: a loose layer is placed behind the barrier first, then the
    feed tops it up (faster). lateral: where a fed floe enters across the
    channel: "random" (uniform over the free width, seeded, clear of the
    floes already there: the paper's procedure) or "lanes" (a row of
    fixed lanes 10 mm apart, jittered by 4 mm)."""
    start: str = "feed"
    rate: float = 40.0                    # floes/s at most
    x: float = 0.3                        # m, entry line
    interval: float = 0.25                # s between feed events
    prefill_spacing: float = 0.146        # m, hexagonal pitch of the prefill layer
    lateral: str = "random"


@dataclass(frozen=True)
class Run:
    """Phases and stopping rules [s, m/s]."""
    phase1_max: float = 400.0             # Phase 1 stops here even if the cover is short
    phase2_max: float = 250.0
    rest_speed: float = 0.002             # mean floe speed below which the ice is at rest
    rest_hold: float = 5.0                # ... for this long
    average: float = 5.0                  # equilibrium forces: mean over the last `average` s
    fail_fraction: float = 0.1            # the boom failed when this fraction of the floes has passed it
    settle: float = 1.0                   # s of still water before the current starts


@dataclass(frozen=True)
class NumericsTable:
    dt: float = Numerics.dt
    skin: float = 0.012                   # m: drifting ice moves 0.2 mm a step; a wide skin means few rebuilds
    max_neighbours: int = Numerics.max_neighbours
    max_static_neighbours: int = Numerics.max_static_neighbours  # static segments (wall cylinders, within reach) per body
    threads: int = 0                      # 0: Taichi's default
    energy_tolerance: float = 0.05        # the run stops if the energy balance error exceeds this [-]
    check_dt: bool = True                 # refuse dt above the stability limit (false: stress tests only)
    rotation: str = Numerics.rotation.name.lower()  # rotational integrator: the paper's, or "exponential"
    reuse_distance: float = 2e-5          # m: resting-pair shortcut (relative pose) (builder.Numerics; 0: off); docs/performance.md


@dataclass(frozen=True)
class Output:
    series_interval: float = 0.1          # s between time-series rows
    snapshot_interval: float = 5.0        # s between body snapshots
    probes: int = 1000                    # thickness probe points
    probe_diameter: float = PROBE_DIAMETER  # m (the paper's)
    checkpoint_interval: float = 30.0     # s of simulated time between checkpoints (restart files)


@dataclass(frozen=True)
class Case:
    name: str = "case"
    description: str = ""
    seed: int = 1
    length_scale: float = 1.0             # Froude length ratio to the CRREL model: the code's fixed lengths scale with it
    channel: Channel = field(default_factory=Channel)
    water: Water = field(default_factory=Water)
    ice: Ice = field(default_factory=Ice)
    friction: FrictionTable = field(default_factory=FrictionTable)
    contact: Contact = field(default_factory=Contact)
    boom: Boom = field(default_factory=Boom)
    feed: Feed = field(default_factory=Feed)
    run: Run = field(default_factory=Run)
    numerics: NumericsTable = field(default_factory=NumericsTable)
    output: Output = field(default_factory=Output)

    @property
    def wall_friction(self) -> float:
        if self.friction.wall >= 0:
            return self.friction.wall
        return 1.0 if self.channel.walls == "rough" else 0.1

    @property
    def barrier_x(self) -> float:
        return self.channel.boom_x - self.channel.barrier_upstream

    @property
    def cover_target_x(self) -> float:
        return self.channel.boom_x - self.channel.cover_upstream


REQUIRED = ("name", "channel", "water")        # in a scene file; every other table has defaults
TABLES = {"channel": Channel, "water": Water, "ice": Ice, "friction": FrictionTable, "boom": Boom,
          "feed": Feed, "run": Run, "numerics": NumericsTable, "output": Output, "contact": Contact}

# (test, what is allowed); keys not listed must be > 0
CHOICES = {"channel.walls": ("rough", "smooth"), "water.area": ("section", "covered"),
           "water.drag_point": ("centre", "underside"), "water.drag_scheme": ("explicit", "implicit"),
           "feed.start": ("feed", "prefill"), "feed.lateral": ("random", "lanes"), "numerics.rotation": ("walton_braun", "exponential"),
           "friction.edge_rule": ("both", "either"), "ice.distribution": DISTRIBUTIONS}
RULES = {
    "channel.cylinder_top": (lambda v: v >= 0, ">= 0 m"),
    "water.cd1": (lambda v: v >= 0, ">= 0"), "water.cd2": (lambda v: v >= 0, ">= 0"),
    "water.vw1": (lambda v: v >= 0, ">= 0 m/s (along +x)"), "water.vw2": (lambda v: v >= 0, ">= 0 m/s (along +x)"),
    "friction.ice_flat": (lambda v: v >= 0, ">= 0"), "friction.ice_edge": (lambda v: v >= 0, ">= 0"),
    "friction.boom": (lambda v: v >= 0, ">= 0"),
    "friction.wall": (lambda v: v >= 0 or v == -1.0, ">= 0, or -1 for the wall type's default"),
    "boom.segments": (lambda v: 1 <= v <= 50, "1 to 50 logs"),
    "boom.cable_damping": (lambda v: v >= 0, ">= 0 N s/m"),
    "boom.end_link": (lambda v: v >= 0, ">= 0 m"),
    "feed.x": (lambda v: v >= 0, ">= 0 m (inside the channel)"),
    "water.cover_fraction": (lambda v: 0 < v <= 1, "a fraction in (0, 1]"),
    "water.section_origin": (lambda v: v >= 0, '>= 0 m (inside the channel), or "apex" (channel.boom_x + boom.sag)'),
    "run.fail_fraction": (lambda v: 0 < v <= 1, "a fraction in (0, 1]"),
    "run.settle": (lambda v: v >= 0, ">= 0 s"),
    "numerics.threads": (lambda v: v >= 0, ">= 0 (0: default)"),
    "numerics.reuse_distance": (lambda v: v >= 0, "0 (off) to 1e-3 m x length_scale"),
    "contact.eta": (lambda v: v >= 0, ">= 0 kg/s"),
    "ice.max_floes": (lambda v: 1 <= v <= 200_000, "1 to 200000"),
    "ice.thickness_cv": (lambda v: 0 <= v <= 1, "0 to 1 (0: one thickness)"),
    "ice.d15": (lambda v: v >= 0, "> 0 m (0: not set)"), "ice.d50": (lambda v: v >= 0, "> 0 m (0: not set)"),
    "ice.d85": (lambda v: v >= 0, "> 0 m (0: not set)"),
    "ice.classes": (lambda v: 1 <= v <= 64, "1 to 64"),
    "ice.thickness_classes": (lambda v: 1 <= v <= 64, "1 to 64"),
    "output.probes": (lambda v: 0 <= v <= 1_000_000, "0 to 1e6"),
    "numerics.max_neighbours": (lambda v: 2 <= v <= 256, "2 to 256"),
    "numerics.max_static_neighbours": (lambda v: 1 <= v <= 64, "1 to 64"),
    "channel.length": (lambda v: 0 < v <= 10_000, "> 0 (at most 10000 m)"),
    "channel.width": (lambda v: 0 < v <= 1_000, "> 0 (at most 1000 m)"),
}
MAX_CYLINDERS = 100_000    # roughness cylinders along one wall
MAX_SECTIONS = 1_000_000   # Eq. 4 drag sections along the channel


def _check_value(key, value, typ, source):
    if typ is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise SceneError(key, value, "a number", source)
        value = float(value)
        if value != value or value in (float("inf"), float("-inf")):
            raise SceneError(key, value, "a finite number", source)
    elif typ is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise SceneError(key, value, "an integer", source)
    elif typ is str:
        if not isinstance(value, str):
            raise SceneError(key, value, "a string", source)
    elif typ is bool:
        if not isinstance(value, bool):
            raise SceneError(key, value, "true or false", source)
        return value
    elif typ is tuple:                    # a list (of numbers or of lists), checked by its table
        if not isinstance(value, (list, tuple)):
            raise SceneError(key, value, "a list", source)
        return tuple(tuple(v) if isinstance(v, (list, tuple)) else v for v in value)
    if key in CHOICES:
        if value not in CHOICES[key]:
            raise SceneError(key, value, "one of " + ", ".join(repr(c) for c in CHOICES[key]), source)
    elif key in RULES:
        ok, allowed = RULES[key]
        if not ok(value):
            raise SceneError(key, value, allowed, source)
    elif typ in (int, float) and not value > 0:
        raise SceneError(key, value, "> 0", source)
    return value


def _types(cls):
    kinds = {"float": float, "int": int, "str": str, "bool": bool, "tuple": tuple}
    return {f.name: kinds[f.type] for f in dataclasses.fields(cls) if f.type in kinds}


APEX = "apex"    # water.section_origin: one section boundary at the boom's apex, channel.boom_x + boom.sag


def case_from_dict(d: dict, source: str | None = None) -> Case:
    """Validate a parsed scene (dict of tables) and return the Case.
    water.section_origin = "apex" becomes channel.boom_x + boom.sag [m] of
    the same case (after any override of either)."""
    if not isinstance(d, dict):
        raise SceneError("scene", type(d).__name__, "a table of keys", source)
    origin = d["water"].get("section_origin") if isinstance(d.get("water"), dict) else None
    if isinstance(origin, str) and origin != APEX:
        raise SceneError("water.section_origin", origin, RULES["water.section_origin"][1], source)
    apex = origin == APEX
    if apex:
        d = dict(d, water={k: v for k, v in d["water"].items() if k != "section_origin"})
    top = _types(Case)
    kw = {}
    for key, value in d.items():
        if key in TABLES:
            if not isinstance(value, dict):
                raise SceneError(key, value, f"a table [{key}]", source)
            types = _types(TABLES[key])
            sub = {}
            for k, v in value.items():
                if k not in types:
                    raise SceneError(f"{key}.{k}", v, "a known key: " + ", ".join(types), source)
                sub[k] = _check_value(f"{key}.{k}", v, types[k], source)
            kw[key] = TABLES[key](**sub)
        elif key in top:
            kw[key] = _check_value(key, value, top[key], source) if key != "seed" else _seed(value, source)
        else:
            raise SceneError(key, value, "a known key or table: " + ", ".join(list(top) + list(TABLES)), source)
    case = Case(**kw)
    if apex:
        case = dataclasses.replace(case, water=dataclasses.replace(
            case.water, section_origin=case.channel.boom_x + case.boom.sag))
    _check_case(case, source)
    return case


def _seed(value, source):
    if isinstance(value, bool) or not isinstance(value, int) or value < 0:
        raise SceneError("seed", value, "an integer >= 0", source)
    return value


def _check_case(c: Case, source):
    ch = c.channel
    if not 0 < c.barrier_x < ch.boom_x < ch.length:
        raise SceneError("channel.barrier_upstream", ch.barrier_upstream,
                         f"0 < boom_x - barrier_upstream < boom_x < length (boom_x = {ch.boom_x}, length = {ch.length})",
                         source)
    if not c.feed.x < c.cover_target_x < c.barrier_x:
        raise SceneError("channel.cover_upstream", ch.cover_upstream,
                         f"feed.x < boom_x - cover_upstream < the barrier at {c.barrier_x:.3g} m", source)
    if ch.walls == "rough" and ch.cylinder_spacing <= ch.cylinder_diameter:
        raise SceneError("channel.cylinder_spacing", ch.cylinder_spacing,
                         f"> channel.cylinder_diameter = {ch.cylinder_diameter} (cylinders must not overlap)", source)
    if ch.walls == "rough" and ch.length > MAX_CYLINDERS * ch.cylinder_spacing:
        raise SceneError("channel.cylinder_spacing", ch.cylinder_spacing,
                         f">= channel.length / {MAX_CYLINDERS} = {ch.length / MAX_CYLINDERS:.3g} m "
                         f"(at most {MAX_CYLINDERS} roughness cylinders along a wall)", source)
    if not c.water.section_origin <= ch.length:
        raise SceneError("water.section_origin", c.water.section_origin,
                         f"0 to channel.length = {ch.length} m", source)
    if ch.length > MAX_SECTIONS * c.water.section_length:
        raise SceneError("water.section_length", c.water.section_length,
                         f">= channel.length / {MAX_SECTIONS} = {ch.length / MAX_SECTIONS:.3g} m "
                         f"(at most {MAX_SECTIONS} drag sections)", source)
    if c.ice.distribution == "uniform" and not c.ice.thickness < c.ice.diameter:
        raise SceneError("ice.thickness", c.ice.thickness, f"< ice.diameter = {c.ice.diameter}", source)
    sizes = check_ice(c.ice, source, c.length_scale)
    d, h = float(sizes.d.max()), float(sizes.h.max())
    if not h < ch.depth:
        key, what = ("ice.thickness", c.ice.thickness) if c.ice.distribution == "uniform" else \
            ("ice.distribution", c.ice.distribution)
        raise SceneError(key, what, f"floes thinner than channel.depth = {ch.depth} (the thickest: {h:.4g} m)",
                         source)
    if c.feed.start == "prefill" and c.feed.prefill_spacing < d:
        raise SceneError("feed.prefill_spacing", c.feed.prefill_spacing,
                         f">= the largest floe diameter {d:.4g} m (floes must not overlap)", source)
    if ch.width <= d + 0.01 * c.length_scale + 2 * (0.5 * ch.cylinder_diameter if ch.walls == "rough" else 0.0):
        raise SceneError("channel.width", ch.width, f"> the largest floe diameter {d:.4g} m + 10 mm x length_scale, "
                         "plus the roughness cylinders' radius on each wall (the feed places floes across it)", source)
    if c.run.average > c.run.phase2_max:
        raise SceneError("run.average", c.run.average, f"<= run.phase2_max = {c.run.phase2_max}", source)
    if c.boom.segment_diameter >= c.boom.segment_length:
        raise SceneError("boom.segment_diameter", c.boom.segment_diameter,
                         f"< boom.segment_length = {c.boom.segment_length} (a log longer than it is thick)", source)
    if not c.boom.density < 1000.0:
        raise SceneError("boom.density", c.boom.density, "< 1000 kg/m^3 (the logs must float)", source)
    if c.numerics.reuse_distance > 1e-3 * c.length_scale:
        raise SceneError("numerics.reuse_distance", c.numerics.reuse_distance,
                         f"0 (off) to {1e-3 * c.length_scale:g} m (1e-3 m x length_scale)", source)
    if c.numerics.check_dt and c.numerics.dt > (lim := stability_limit_of(c)):
        raise SceneError("numerics.dt", c.numerics.dt,
                         f"at most the stability limit {lim:.3g} s of this scene (2 sqrt(m/k_n) for its "
                         f"lightest body, rim contacts included)", source)
    if c.output.snapshot_interval < c.output.series_interval:
        raise SceneError("output.snapshot_interval", c.output.snapshot_interval,
                         f">= output.series_interval = {c.output.series_interval} s", source)
    if c.numerics.dt > c.output.series_interval:
        raise SceneError("numerics.dt", c.numerics.dt,
                         f"<= output.series_interval = {c.output.series_interval} s", source)


def stability_limit_of(c: Case) -> float:
    """The builder's stability limit (builder.stability_limit) for this
    case's floes (every shape class) and logs, with its contact stiffness
    [s]."""
    import numpy as np
    from ..engine.shapes import capsule_mass_properties, disk_mass_properties
    from ..model.builder import stability_limit
    from ..model.floesizes import floe_sizes
    from ..model.materials import RHO_ICE
    sizes = floe_sizes(c.ice, c.length_scale)
    R1 = 0.5 * sizes.d - 0.5 * sizes.h
    r = 0.5 * c.boom.segment_diameter
    props = [disk_mass_properties(a, b, RHO_ICE) for a, b in zip(R1, 0.5 * sizes.h)]
    props.append(capsule_mass_properties(0.5 * c.boom.segment_length - r, r, c.boom.density))
    mass = np.array([p.mass for p in props])
    inertia = np.array([[p.inertia_transverse, p.inertia_transverse, p.inertia_axis] for p in props])
    return stability_limit(mass, np.r_[R1, 0.5 * c.boom.segment_length - r], inertia, c.contact.kn)


def scenes_dir() -> Path:
    """The built-in scene files: ticeboom/scenes/ in an installed package
    (package data), scenes/ beside the package in a source checkout."""
    here = Path(__file__).resolve().parents[1]          # the ticeboom package
    for d in (here / "scenes", here.parent / "scenes"):
        if d.is_dir() and any(d.glob("*.toml")):
            return d
    raise SceneError("scenes", str(here / "scenes"), "the built-in scene files (reinstall ticeboom)")


def builtin_scenes() -> list[str]:
    """Names of the built-in scenes ("quick_rough", ..., "sweeps/quick_vw2")."""
    d = scenes_dir()
    return sorted(str(p.relative_to(d).with_suffix("")) for p in d.rglob("*.toml"))


def resolve_scene(name_or_path) -> Path:
    """A scene (or sweep) file: an existing path as given, else a built-in
    scene by name, with or without ".toml" ("quick_rough",
    "sweeps/quick_vw2"). SceneError naming the built-in scenes otherwise."""
    path = Path(name_or_path)
    if path.is_file():
        return path
    if not path.is_absolute():
        p = scenes_dir() / path
        for cand in (p, p.with_name(p.name + ".toml")):
            if cand.is_file():
                return cand
    raise SceneError("scene", str(name_or_path), "an existing .toml file or a built-in scene: "
                     + ", ".join(builtin_scenes()) + " (`ticeboom scenes` lists them)")


def load_case(path, overrides: dict | None = None) -> Case:
    """Read and validate a scene file (a path or a built-in scene's name,
    resolve_scene); overrides {"table.key": value} replace values (e.g.
    {"seed": 3, "numerics.dt": 2e-3}) before validation."""
    path = resolve_scene(path)
    try:
        d = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as e:
        raise SceneError("scene", str(path), f"valid TOML ({e})") from None
    for key, value in (overrides or {}).items():
        tab, _, k = key.rpartition(".")
        if tab:
            d.setdefault(tab, {})[k] = value
        else:
            d[k] = value
    case = case_from_dict(d, source=str(path))
    for key in REQUIRED:
        if key not in d:
            raise SceneError(key, None, f"present: a scene file states {', '.join(REQUIRED)} "
                                        "(the case's name, its channel and its water)", str(path))
    return case


def case_to_dict(c: Case) -> dict:
    """The case as plain tables (for the run file and summary), lists where
    the case holds tuples: the tables as JSON gives them back."""
    return json.loads(json.dumps(dataclasses.asdict(c)))


def parse_overrides(items: list[str]) -> dict:
    """["numerics.dt=2e-3", "seed=3"] -> {"numerics.dt": 0.002, "seed": 3} (TOML values)."""
    out = {}
    for it in items or []:
        key, sep, val = it.partition("=")
        if not sep or not key.strip():
            raise SceneError("--set", it, "KEY=VALUE, e.g. numerics.dt=2e-3")
        try:
            out[key.strip()] = tomllib.loads(f"v = {val.strip()}")["v"]
        except tomllib.TOMLDecodeError:
            out[key.strip()] = val.strip()
    return out
