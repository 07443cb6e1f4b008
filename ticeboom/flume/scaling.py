"""Froude scaling of a scene (docs/physics.md, "Froude scaling").

A scene scaled by the length ratio lambda is Froude-similar to the
original: lengths x lambda, speeds and times x lambda^(1/2), masses and
forces x lambda^3 (densities, gravity and every ratio unchanged), contact
stiffness x lambda^2, normal viscosity x lambda^(5/2). Its equations of
motion are the original's in other units, so a scaled run is the original
run up to floating point.

DIMENSION gives the exponent of lambda for each kind of quantity, KEYS the
kind of every scene key (every field of every scene table: a test fails
when a key is added without an entry). The code's own fixed lengths,
speeds and times (feed clearances, plate depths, the speed guard, ...)
scale with the scene's `length_scale` (froude), which scale_case
multiplies by lambda like every other length.
"""
from __future__ import annotations

import dataclasses
import json
from pathlib import Path

from ..errors import SceneError
from .scenefile import TABLES, Case, load_case, resolve_scene

# exponent of lambda per kind of quantity
DIMENSION = {
    "length": 1.0,          # m
    "speed": 0.5,           # m/s
    "time": 0.5,            # s
    "rate": -0.5,           # 1/s
    "stiffness": 2.0,       # N/m (contact, cable)
    "damping": 2.5,         # kg/s = N s/m (contact viscosity, cable damping)
    "ratio": 0.0,           # dimensionless: coefficients, fractions, densities (kg/m^3, unchanged)
    "count": 0.0,           # integers: counts, slots, seeds
    "choice": 0.0,          # strings and switches
}

# the kind of every scene key: "table.key", or "key" at the top level
KEYS = {
    "name": "choice", "description": "choice", "seed": "count", "length_scale": "length",
    "channel.length": "length", "channel.width": "length", "channel.depth": "length", "channel.boom_x": "length",
    "channel.barrier_upstream": "length", "channel.cover_upstream": "length", "channel.walls": "choice",
    "channel.cylinder_spacing": "length", "channel.cylinder_diameter": "length", "channel.cylinder_top": "length",
    "water.cd1": "ratio", "water.vw1": "speed", "water.cd2": "ratio", "water.vw2": "speed", "water.area": "choice",
    "water.section_length": "length", "water.section_origin": "length", "water.cover_fraction": "ratio", "water.drag_point": "choice", "water.drag_scheme": "choice",
    "ice.diameter": "length", "ice.thickness": "length", "ice.max_floes": "count", "ice.distribution": "choice",
    "ice.d15": "length", "ice.d50": "length", "ice.d85": "length", "ice.thickness_cv": "ratio",
    "ice.classes": "count", "ice.thickness_classes": "count", "ice.sizes": "length", "ice.weights": "ratio",
    "friction.ice_flat": "ratio", "friction.ice_edge": "ratio", "friction.boom": "ratio", "friction.wall": "ratio",
    "friction.edge_rule": "choice",
    "contact.kn": "stiffness", "contact.eta": "damping", "contact.kt_ratio": "ratio",
    "boom.segments": "count", "boom.segment_length": "length", "boom.segment_diameter": "length",
    "boom.density": "ratio", "boom.sag": "length", "boom.end_link": "length",
    "boom.cable_stiffness": "stiffness", "boom.cable_damping": "damping",
    "feed.start": "choice", "feed.rate": "rate", "feed.x": "length", "feed.interval": "time",
    "feed.prefill_spacing": "length", "feed.lateral": "choice",
    "run.phase1_max": "time", "run.phase2_max": "time", "run.rest_speed": "speed", "run.rest_hold": "time",
    "run.average": "time", "run.fail_fraction": "ratio", "run.settle": "time",
    "numerics.dt": "time", "numerics.skin": "length", "numerics.max_neighbours": "count",
    "numerics.max_static_neighbours": "count", "numerics.threads": "count", "numerics.energy_tolerance": "ratio",
    "numerics.check_dt": "choice", "numerics.rotation": "choice", "numerics.reuse_distance": "length",
    "output.series_interval": "time", "output.snapshot_interval": "time", "output.probes": "count",
    "output.probe_diameter": "length", "output.checkpoint_interval": "time",
}


def scene_keys() -> list[str]:
    """Every key of a scene file ("table.key", top-level keys bare), from the dataclasses."""
    top = [f.name for f in dataclasses.fields(Case) if f.name not in TABLES]
    return top + [f"{t}.{f.name}" for t, cls in TABLES.items() for f in dataclasses.fields(cls)]


def exponent(key: str) -> float:
    """The exponent of lambda by which the scene key scales."""
    if key not in KEYS:
        raise SceneError(key, None, "a key with a Froude dimension in ticeboom.flume.scaling.KEYS")
    return DIMENSION[KEYS[key]]


def froude(value: float, kind: str, lam: float) -> float:
    """value x lam^DIMENSION[kind]: a quantity of that kind at length ratio lam
    (exactly value at lam = 1); a tuple (ice.sizes) entry by entry."""
    e = DIMENSION[kind]
    if isinstance(value, tuple):
        return tuple(froude(v, kind, lam) for v in value)
    return value if e == 0.0 else value * lam ** e


def check_factor(lam, field: str = "--factor") -> float:
    """lam as a float; SceneError unless a finite number > 0."""
    if isinstance(lam, bool) or not isinstance(lam, (int, float)) or not 0 < lam < float("inf"):
        raise SceneError(field, lam, "a length ratio lambda > 0 (e.g. 25: the prototype of a 1:25 model)")
    return float(lam)


def _scale_table(obj, prefix: str, lam: float):
    kw = {}
    for f in dataclasses.fields(obj):
        if prefix == "" and f.name in TABLES:
            continue
        key = f"{prefix}{f.name}"
        exponent(key)                         # refuses a key without an entry
        kw[f.name] = froude(getattr(obj, f.name), KEYS[key], lam)
    return dataclasses.replace(obj, **kw)


def scale_case(case: Case, lam: float) -> Case:
    """The Froude-similar case at length ratio lam (every key by KEYS and
    DIMENSION; length_scale multiplied by lam). scale_case(c, 1) == c."""
    lam = check_factor(lam, "lambda")
    tables = {t: _scale_table(getattr(case, t), f"{t}.", lam) for t in TABLES}
    return dataclasses.replace(_scale_table(case, "", lam), **tables)


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    return json.dumps(v)                      # a TOML basic string


def case_to_toml(case: Case, header: str = "") -> str:
    """The case as a scene file stating every key (header: comment lines)."""
    lines = [f"# {h}" if h else "#" for h in header.splitlines()]
    for f in dataclasses.fields(Case):
        if f.name not in TABLES:
            lines.append(f"{f.name} = {_toml_value(getattr(case, f.name))}")
    for t in TABLES:
        lines += ["", f"[{t}]"]
        sub = getattr(case, t)
        lines += [f"{f.name} = {_toml_value(getattr(sub, f.name))}" for f in dataclasses.fields(sub)]
    return "\n".join(lines) + "\n"


def scale_scene_file(scene, lam: float, out, name: str | None = None) -> Case:
    """Write the Froude-similar scene of a scene file (a path or a built-in
    scene's name) at length ratio lam to out, named `name` (default
    NAME_xLAM), with a header saying from which file; read it back (so it
    is validated) and return its case."""
    lam = check_factor(lam)
    src = resolve_scene(scene)
    case = scale_case(load_case(src), lam)
    case = dataclasses.replace(case, name=name or f"{case.name}_x{lam:g}")
    out = Path(out)
    if out.resolve() == src.resolve():
        raise SceneError("--out", str(out), "a file other than the scene it scales")
    header = (f"Froude-scaled by lambda = {lam:g} from {src}: lengths x lambda, speeds and times\n"
              f"x lambda^(1/2), stiffnesses x lambda^2, viscosities x lambda^(5/2) (docs/physics.md,\n"
              f"\"Froude scaling\"). Written by `ticeboom scale`; every key stated.")
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(case_to_toml(case, header))
    return load_case(out)
