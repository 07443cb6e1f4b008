"""The built-in demo: a loose three-layer stack of floes on a bed inside four
walls, settling into a pile. Writes summary.json, loads.csv and energy.csv."""
import csv
import json
import sys
import time
from pathlib import Path

import numpy as np

from .builder import SceneBuilder
from .materials import PAPER_R2
from .packs import dense_pack


def demo_scene(floes: int = 300, seed: int = 1) -> SceneBuilder:
    """`floes` paper floes stacked in three loose brick layers (1 mm gaps) on a
    bed inside four walls, with small random velocities: they settle into a
    pile. (The contact stiffness of Table 3 is meant for floating ice at
    ~0.2 m/s; dropping dry floes from height would overlap them beyond their
    thickness.)"""
    rng = np.random.default_rng(seed)
    sb = dense_pack(floes, layers=3, seed=seed)
    n = sb._bodies[-1]["v"]
    n[:] = rng.normal(scale=0.05, size=n.shape)
    return sb


def run_demo(out: Path, floes: int = 300, seconds: float = 4.0, seed: int = 1, progress: bool = True) -> dict:
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    sim = demo_scene(floes, seed).build()
    names = sim.static_names()
    steps = int(round(seconds / sim.dt[None]))
    chunk = 100
    loads_rows, energy_rows = [], []
    for done in range(0, steps, chunk):
        m = min(chunk, steps - done)
        L = sim.advance(m)
        loads_rows.append(L[-1])
        e = sim.energy()
        energy_rows.append([sim.time, e.kinetic_translation, e.kinetic_rotation, e.potential, e.elastic_normal,
                            e.elastic_tangential, e.damping, e.slip, e.balance_error])
        if progress:
            rate = (done + m) / (time.perf_counter() - t0)
            sys.stderr.write(f"\r  t = {sim.time:6.2f} s / {seconds:.2f} s   {floes} floes   "
                             f"{rate:7.0f} steps/s   ETA {(steps - done - m) / rate:5.0f} s ")
    if progress:
        sys.stderr.write("\n")
    with open(out / "loads.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["time_s"] + [f"{n}_{c}" for n in names for c in ("Fx_N", "Fy_N", "Fz_N")])
        for k, row in enumerate(loads_rows):
            w.writerow([energy_rows[k][0]] + [f"{v:.9g}" for g in row for v in g[:3]])
    with open(out / "energy.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["time_s", "kinetic_translation_J", "kinetic_rotation_J", "potential_J", "elastic_normal_J",
                    "elastic_tangential_J", "damping_J", "slip_J", "balance_error"])
        w.writerows(energy_rows)
    st = sim.state()
    weight = float(sim.scene.mass.sum() * 9.81)
    bed = loads_rows[-1][names.index("bed")]
    e = sim.energy()
    summary = dict(floes=floes, sim_time_s=sim.time, steps=sim.step_count, dt_s=sim.dt[None],
                   wall_time_s=time.perf_counter() - t0, rebuilds=sim.rebuild_count,
                   contacts=sim.contact_count(), pile_height_m=float(st["x"][:, 2].max() + PAPER_R2),
                   weight_N=weight, bed_load_z_N=float(-bed[2]), energy_balance_error=e.balance_error,
                   dissipated_J=e.dissipated)
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    return summary
