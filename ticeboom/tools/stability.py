"""Stability stress: the largest stable time step per scene kind.

For each small scene the largest dt is bisected (geometrically) for which a
fixed simulated time runs without the InstabilityError guard firing and with
a closed energy balance (Simulation.energy().balance_error below 5 %). It is
compared with the estimates

    2 sqrt(m / k_n)        (centre-line contact of the lightest body against a fixed one)
    2 sqrt(m_rim / k_n)    (m_rim = 1/(1/m + R1^2/I_t): a force at a flat floe's rim;
                            about half the above for the paper's floes; the
                            builder's check, builder.stability_limit)

and, above the limit, the run is shown to stop with the guard's message.

Each scene is built (and compiled) once; every trial restores the state
captured right after the build (all device fields and the step counters),
sets dt with Simulation.set_dt (so dt may exceed the builder's check) and
runs ceil(T / dt) steps.

    python -m ticeboom.tools.stability [--scenes ...] [--out docs/results/stability.json]
    ticeboom stability --out docs/results/stability.json
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time

import numpy as np

from ..errors import ContactOverflowError, InstabilityError
from ..model.builder import Numerics, SceneBuilder, stability_limit
from ..model.materials import PAPER_R1, PAPER_R2, add_paper_materials

BALANCE_LIMIT = 0.05
MIN_STEPS = 20      # fewer steps than this over the simulated time do not resolve the scene
                    # (bodies can step over each other), so such a trial never counts as stable


# ---------------------------------------------------------------- scenes
def _pack(n, sphere, layers, dt):
    from ..model.packs import dense_pack
    return dense_pack(n, sphere=sphere, layers=layers, dt=dt)


def impact_scene(dt: float, speed: float = 2.0) -> SceneBuilder:
    """Two flat floes meeting rim to rim at `speed` [m/s] (each speed/2), no gravity."""
    sb = SceneBuilder(numerics=Numerics(dt=dt), gravity=(0.0, 0.0, 0.0))
    add_paper_materials(sb)
    r = PAPER_R1 + PAPER_R2 + 1e-3
    sb.add_floes([[-r, 0, 0], [r, 0, 0]], PAPER_R1, PAPER_R2, v=[[0.5 * speed, 0, 0], [-0.5 * speed, 0, 0]])
    sb.set_domain((-0.5, -0.3, -0.3), (0.5, 0.3, 0.3))
    return sb


def pinned_scene(dt: float, push: float = 2.0) -> SceneBuilder:
    """A flat floe between a vertical roughness cylinder (static segment, the
    floe's diameter) and a boom log (dynamic capsule of the flume's size)
    pressed towards the cylinder by a body force of `push` m/s^2 along -x."""
    sb = SceneBuilder(numerics=Numerics(dt=dt), gravity=(-push, 0.0, 0.0))
    add_paper_materials(sb)
    rc = PAPER_R1 + PAPER_R2
    sb.add_static_segment((0, 0, -0.2), (0, 0, 0.2), rc, "wall", name="cylinder")
    xf = rc + PAPER_R1 + PAPER_R2 + 1e-3
    sb.add_floes([[xf, 0, 0]], PAPER_R1, PAPER_R2)
    r_log, half = 0.014, 0.5 * 0.305 - 0.014
    sb.add_segment((xf + PAPER_R1 + PAPER_R2 + r_log + 1e-3, 0, 0), (0, 1, 0), half, r_log, "boom",
                   roll_locked=True)
    sb.set_domain((-0.3, -0.4, -0.3), (0.6, 0.4, 0.3))
    return sb


def pile_scene(dt: float, layers: int = 8, side: int = 3, gap: float = 1e-3) -> SceneBuilder:
    """A deep pile: `layers` layers of side x side flat floes stacked face on
    face (each floe straight above the one below, a gap apart) on a bed
    inside four walls a gap clear of the floes; gravity on. The bottom
    contacts carry the weight of layers - 1 floes."""
    sb = SceneBuilder(numerics=Numerics(dt=dt))
    add_paper_materials(sb)
    d = 2 * (PAPER_R1 + PAPER_R2)
    pitch = d + gap
    x = np.array([[i * pitch, j * pitch, PAPER_R2 + k * (2 * PAPER_R2 + gap)]
                  for k in range(layers) for i in range(side) for j in range(side)])
    lo, hi = -0.5 * d - gap, (side - 1) * pitch + 0.5 * d + gap
    sb.add_plane((0, 0, 0), (0, 0, 1), "bed", name="bed")
    for nm, p, nrm in (("wall_x0", (lo, 0, 0), (1, 0, 0)), ("wall_x1", (hi, 0, 0), (-1, 0, 0)),
                       ("wall_y0", (0, lo, 0), (0, 1, 0)), ("wall_y1", (0, hi, 0), (0, -1, 0))):
        sb.add_plane(p, nrm, "wall", name=nm)
    sb.add_floes(x, PAPER_R1, PAPER_R2)
    sb.set_domain((lo - d, lo - d, -d), (hi + d, hi + d, x[:, 2].max() + d))
    return sb


SCENES = {
    # name: (builder factory taking dt, simulated time [s], what)
    "disk_pack": (lambda dt: _pack(72, False, 2, dt), 0.3, "72 flat floes, 2 layers, bed and walls"),
    "sphere_pack": (lambda dt: _pack(72, True, 2, dt), 0.4, "72 spheres (R1 = 0), 2 nested layers"),
    "deep_pile": (pile_scene, 0.3, "8 layers of 3 x 3 flat floes stacked face on face"),
    "impact": (impact_scene, 0.1, "two floes rim to rim at 2 m/s, no gravity"),
    "pinned": (pinned_scene, 0.3, "floe pinned between a boom log and a wall cylinder, 2 m/s^2 push"),
}


# ---------------------------------------------------------------- snapshots
def _fields(sim) -> dict:
    from taichi.lang.field import Field
    return {k: v for k, v in vars(sim).items() if isinstance(v, Field)}


def snapshot(sim) -> dict:
    """All device fields and the scalar host state of a Simulation (its
    field blocks, which hold compiled kernels, stay with it)."""
    import copy
    host = {k: copy.deepcopy(v) for k, v in vars(sim).items()
            if isinstance(v, (bool, int, float, type(None), dict)) and not k.startswith("__") and k != "_blocks"}
    return dict(fields=sim._field_block(tuple(_fields(sim))).to_numpy(), host=host)


def restore(sim, snap: dict):
    sim._field_block(tuple(snap["fields"])).from_numpy(snap["fields"])
    import copy
    for k, v in snap["host"].items():
        setattr(sim, k, copy.deepcopy(v))


# ---------------------------------------------------------------- trials
def estimates(scene) -> dict:
    """2 sqrt(m/k_n) for the lightest body, and the builder's rim estimate."""
    m, kn = scene.mass, scene.contact.kn
    return dict(centre=float(2.0 * np.sqrt(m.min() / kn)),
                rim=stability_limit(m, scene.R1, scene.inertia, kn))


def trial(sim, snap, dt: float, T: float) -> dict:
    """Run ceil(T/dt) steps at dt from the snapshot. Returns the outcome:
    reason 'guard' (InstabilityError, with its message), 'overflow', or the
    energy measures: growth (energy created: stored + dissipated - work
    - initial stored, over dissipated + kinetic) and balance_error; reason
    'energy growth' above BALANCE_LIMIT, 'unresolved' for fewer than
    MIN_STEPS steps; None: stable."""
    restore(sim, snap)
    e0 = sim.energy()
    sim.set_dt(dt)
    steps = max(1, int(math.ceil(T / dt)))
    out = dict(dt=dt, steps=steps, reason=None)
    try:
        sim.advance(steps, loads=False)
    except InstabilityError as e:
        out.update(reason="guard", message=str(e))
        return out
    except ContactOverflowError as e:
        out.update(reason="overflow", message=str(e))
        return out
    e = sim.energy()
    ke = lambda r: r.kinetic_translation + r.kinetic_rotation  # noqa: E731
    created = e.stored + e.dissipated - e.drag_work - e.exchanged - e0.stored
    scale = e.dissipated + ke(e) + ke(e0)
    out.update(growth=float(created / scale) if scale > 0 else 0.0, balance_error=float(e.balance_error))
    if not (np.isfinite(out["growth"]) and np.isfinite(out["balance_error"])):
        out.update(reason="nan", message="non-finite energy")
    elif out["growth"] > BALANCE_LIMIT:
        out.update(reason="energy growth", message=f"energy grew by {out['growth']:.3g} of the energy scale")
    elif steps < MIN_STEPS:
        out.update(reason="unresolved", message=f"{steps} steps < {MIN_STEPS}: bodies may step over each other")
    return out


def stable(t: dict) -> bool:
    """No guard, finite, energy not growing by more than BALANCE_LIMIT."""
    return t["reason"] is None


def balanced(t: dict) -> bool:
    """Stable and |balance error| below BALANCE_LIMIT (accurate enough)."""
    return t["reason"] is None and t["balance_error"] <= BALANCE_LIMIT


def bisect_scene(name: str, iters: int = 7, T: float | None = None, verbose: bool = True) -> dict:
    """Largest stable dt of one scene kind (and the largest with a closed
    energy balance), the estimates, and the guard above the limit."""
    factory, T0, what = SCENES[name]
    T = T0 if T is None else T
    probe = factory(1e-4).freeze()
    est = estimates(probe)
    dt0 = 0.2 * est["rim"]
    t0 = time.perf_counter()
    sim = factory(dt0).build()
    snap = snapshot(sim)
    done: dict[float, dict] = {}

    def run(dt):
        if dt not in done:
            r = done[dt] = trial(sim, snap, dt, T)
            if verbose:
                print(f"  {name:12s} dt = {1e3 * dt:8.3f} ms  {r['steps']:5d} steps  "
                      f"{r['reason'] or 'stable'}  balance {r.get('balance_error', float('nan')):.3g}",
                      file=sys.stderr, flush=True)
        return done[dt]

    def search(ok, lo, hi):
        """(largest dt with ok, smallest without) by geometric bisection; lo ok, hi not."""
        while ok(run(hi)):
            lo, hi = hi, 2.0 * hi
            if hi > 64 * est["centre"]:
                return lo, None
        for _ in range(iters):
            mid = math.sqrt(lo * hi)
            if ok(run(mid)):
                lo = mid
            else:
                hi = mid
        return lo, hi

    res = dict(scene=name, what=what, bodies=sim.n, simulated_time_s=T,
               estimate_centre_s=est["centre"], estimate_rim_s=est["rim"])
    lo = 0.25 * est["rim"]
    while not balanced(run(lo)) and lo > 1e-3 * est["rim"]:
        lo *= 0.5
    if not balanced(run(lo)):
        res.update(dt_max_s=None, dt_balanced_s=None, note=f"not balanced even at {lo:.3g} s")
        hi = lo
    else:
        dmax, hi = search(stable, lo, 4.0 * est["centre"])
        dbal, _ = search(balanced, lo, dmax if not balanced(run(dmax)) else (hi or 2 * dmax))
        res.update(dt_max_s=dmax, dt_unstable_s=hi, dt_balanced_s=dbal,
                   ratio_to_centre=dmax / est["centre"], ratio_to_rim=dmax / est["rim"],
                   balanced_ratio_to_centre=dbal / est["centre"])
        f = run(hi) if hi else None
        res["failure_above"] = None if f is None else dict(dt_s=hi, reason=f["reason"], message=f.get("message"),
                                                           balance_error=f.get("balance_error"))
    # above the limit: the guard stops the run with its message
    guard = None
    for fac in (1.0, 1.5, 2.0, 4.0, 8.0, 16.0):
        r = run((hi or lo) * fac)
        if r["reason"] == "guard":
            guard = dict(dt_s=r["dt"], message=r["message"])
            break
    res["guard"] = guard
    res["trials"] = [{k: v for k, v in done[dt].items() if k != "message"} for dt in sorted(done)]
    res["wall_s"] = time.perf_counter() - t0
    return res


def table(results: list[dict]) -> str:
    """Markdown table of bisect_scene results (times in ms)."""
    def ms(v):
        return "-" if v is None else f"{1e3 * v:.2f}"

    def ratio(r, key):
        return "-" if r.get("dt_max_s") is None else f"{r[key]:.2f}"

    lines = ["| scene | bodies | 2 sqrt(m/k) [ms] | rim estimate [ms] | largest stable dt [ms] "
             "| / 2 sqrt(m/k) | / rim | failure above | largest dt, balance < 5 % [ms] | guard fired at dt [ms] |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for r in results:
        g, f = r["guard"], r.get("failure_above")
        lines.append(f"| {r['scene']}: {r['what']} | {r['bodies']} | {ms(r['estimate_centre_s'])} | "
                     f"{ms(r['estimate_rim_s'])} | {ms(r.get('dt_max_s'))} | {ratio(r, 'ratio_to_centre')} | "
                     f"{ratio(r, 'ratio_to_rim')} | {'-' if f is None else f['reason']} | "
                     f"{ms(r.get('dt_balanced_s'))} | {'-' if g is None else ms(g['dt_s'])} |")
    return "\n".join(lines)


def main(args) -> int:
    from ..runtime import init
    init("cpu", threads=getattr(args, "threads", 1) or 1)
    names = args.scenes or list(SCENES)
    results = []
    for nm in names:
        if nm not in SCENES:
            print(f"unknown scene {nm!r}: one of {sorted(SCENES)}", file=sys.stderr)
            return 2
        r = bisect_scene(nm, T=getattr(args, 'time', None))
        results.append(r)
        g = r["guard"]
        print(f"{nm}: largest stable dt {r.get('dt_max_s')} s; 2 sqrt(m/k) = {r['estimate_centre_s']:.4g} s, "
              f"rim estimate {r['estimate_rim_s']:.4g} s", flush=True)
        print(f"  guard: {g['message'] if g else 'did not fire up to 16x the limit'}", flush=True)
    print(table(results))
    if args.out:
        import os
        old = []
        if os.path.exists(args.out):             # keep the other scenes' results
            with open(args.out) as f:
                old = [r for r in json.load(f).get("results", []) if r["scene"] not in names]
        order = {nm: k for k, nm in enumerate(SCENES)}
        allr = sorted(old + results, key=lambda r: order.get(r["scene"], 99))
        with open(args.out, "w") as f:
            json.dump(dict(balance_limit=BALANCE_LIMIT, results=allr), f, indent=1)
    return 0


if __name__ == "__main__":
    p = argparse.ArgumentParser(prog="python -m ticeboom.tools.stability")
    p.add_argument("--scenes", nargs="+", default=None)
    p.add_argument("--time", type=float, default=None, help="simulated time per trial [s] (default per scene)")
    p.add_argument("--out", default=None)
    p.add_argument("--threads", type=int, default=1)
    sys.exit(main(p.parse_args()))
