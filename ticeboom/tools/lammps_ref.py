"""LAMMPS reference for the sphere-mode benchmark.

Writes a LAMMPS data file and input script for exactly the pack of
``ticeboom.model.packs.dense_pack(n, sphere=True)`` (positions, diameters, masses
as density, the bed and the four walls, gravity, dt, skin) with the same
contact law, runs ``lmp`` on it and parses the timing and the final state.

Mapping of the contact law (ticeboom: ``contact_law.py``; LAMMPS: pair_style
gran/hooke/history and fix wall/gran hooke/history)::

    ticeboom  F_n = k_n delta - eta v_n         (eta [kg/s], the same for every contact)
    LAMMPS    F_n = k_n delta - m_eff gamma_n v_n,  m_eff = m_i m_j/(m_i + m_j)
                                                   (m_i for a wall)
    so        gamma_n = eta / m_eff: 2 eta / m for two equal spheres, eta / m at a wall.

    tangential: both F_t = -k_t (accumulated tangential displacement),
    kept in the tangent plane and capped at mu |F_n|; k_t = kt_ratio k_n,
    no tangential dashpot (gamma_t = 0, dampflag 0).

Friction: a sphere has no face, so every ticeboom sphere-sphere contact is
a rim-to-rim contact and takes mu_edge (ice/ice 0.9 with the Table 3
preset); sphere-wall and sphere-bed contacts take the wall value (1.0,
rough). Known small differences: LAMMPS does not clamp F_n at zero at the
end of a contact (the dashpot may pull); its Coulomb cap uses |F_n| of the
same step; the integrators are both second order (ticeboom leapfrog with
Walton-Braun rotation, LAMMPS velocity Verlet, nve/sphere). Neighbour
lists: the same skin, rebuilt when a body moved half the skin (LAMMPS
``neigh_modify delay 0 every 1 check yes``).

Two processes are run as ``mpirun -np 2`` (the Debian build has no OPENMP
package); one as plain ``lmp``.
"""
from __future__ import annotations

import os
import re
import shutil
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np

LOOP_RE = re.compile(r"Loop time of ([0-9.eE+-]+) on (\d+) procs for (\d+) steps with (\d+) atoms")
NEIGH_RE = re.compile(r"Neighbor list builds\s*=\s*(\d+)")


def lammps_binary() -> str | None:
    """Path of `lmp` (Debian package lammps), or None."""
    return shutil.which("lmp")


def lammps_version(lmp: str) -> str:
    try:
        out = subprocess.run([lmp, "-h"], capture_output=True, text=True, timeout=30).stdout
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    for line in out.splitlines():
        if "Large-scale Atomic/Molecular" in line:
            return line.split(" - ", 1)[-1].strip()
    return "unknown"


def law_parameters(scene) -> dict:
    """LAMMPS coefficients equal to the scene's contact law (see module doc)."""
    con = scene.contact
    m = float(scene.mass[0])
    if not np.allclose(scene.mass, m) or not np.allclose(scene.R1, 0.0):
        raise ValueError("the LAMMPS reference needs equal spheres (dense_pack(n, sphere=True))")
    ice = scene.material[0]
    mu_pair = float(scene.mu_edge[ice, ice])        # spheres: every contact is rim-to-rim (module doc)
    walls = {}
    for p, (pt, nrm) in enumerate(zip(scene.plane_point, scene.plane_normal)):
        mp = scene.plane_material[p]
        walls[scene.static_names[p]] = dict(point=pt.tolist(), normal=nrm.tolist(),
                                           mu=float(scene.mu_flat[ice, mp]))
    return dict(kn=con.kn, kt=con.kt_ratio * con.kn, eta=con.eta, mass=m,
                gamma_n_pair=con.eta / (0.5 * m), gamma_n_wall=con.eta / m,
                mu_pair=mu_pair, walls=walls, dt=scene.numerics.dt, skin=scene.numerics.skin,
                gravity=scene.gravity.tolist())


def _wall_args(walls: dict) -> list[tuple[str, str, str, float]]:
    """Group the pack's axis-aligned planes into LAMMPS wallstyles
    (zplane lo NULL, xplane lo hi, yplane lo hi): (style, lo, hi, mu)."""
    by_axis: dict[int, dict] = {}
    for w in walls.values():
        nrm = np.asarray(w["normal"])
        ax = int(np.argmax(np.abs(nrm)))
        if not np.isclose(abs(nrm[ax]), 1.0):
            raise ValueError(f"plane normal {nrm.tolist()} is not axis-aligned")
        side = "lo" if nrm[ax] > 0 else "hi"
        d = by_axis.setdefault(ax, {"mu": w["mu"]})
        if not np.isclose(d["mu"], w["mu"]):
            raise ValueError("the two planes of one axis need the same friction")
        d[side] = float(w["point"][ax])
    out = []
    for ax, d in sorted(by_axis.items(), key=lambda kv: (kv[0] != 2, kv[0])):
        out.append(("xyz"[ax] + "plane", _f(d["lo"]) if "lo" in d else "NULL",
                    _f(d["hi"]) if "hi" in d else "NULL", d["mu"]))
    return out


def _f(v) -> str:
    """A float as LAMMPS reads it, exactly (shortest round-trip repr)."""
    return repr(float(v))


def write_inputs(n: int, folder, steps: int, settle: int, scene=None, repeat: int = 1) -> Path:
    """Write data.pack and in.pack for dense_pack(n, sphere=True) into folder.
    Returns the input script's path. After `run settle` come `repeat` timed
    `run steps`."""
    if scene is None:
        from ..model.packs import dense_pack
        scene = dense_pack(n, sphere=True).freeze()
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    law = law_parameters(scene)
    x = scene.x
    d = 2.0 * scene.R2
    vol = np.pi / 6.0 * d ** 3
    rho = scene.mass / vol                                   # LAMMPS: mass = density * pi d^3 / 6
    lo, hi = scene.domain_lo, scene.domain_hi
    lines = [f"LAMMPS data file: ticeboom dense_pack({n}, sphere=True)", "",
             f"{len(x)} atoms", "1 atom types", "",
             f"{_f(lo[0])} {_f(hi[0])} xlo xhi", f"{_f(lo[1])} {_f(hi[1])} ylo yhi", f"{_f(lo[2])} {_f(hi[2])} zlo zhi",
             "", "Atoms # sphere", ""]
    lines += [f"{i + 1} 1 {_f(d[i])} {_f(rho[i])} {_f(x[i, 0])} {_f(x[i, 1])} {_f(x[i, 2])}" for i in range(len(x))]
    (folder / "data.pack").write_text("\n".join(lines) + "\n")
    g = np.asarray(law["gravity"])
    gmag = float(np.linalg.norm(g))
    gdir = " ".join(_f(c) for c in (g / gmag if gmag > 0 else np.array([0.0, 0.0, -1.0])))
    kn, kt = law["kn"], law["kt"]
    inp = [
        f"# ticeboom dense_pack({n}, sphere=True): same pack and contact law as ticeboom's sphere mode",
        f"# eta = {law['eta']} kg/s -> gamma_n = eta/m_eff: pairs {_f(law['gamma_n_pair'])}, walls {_f(law['gamma_n_wall'])} 1/s",
        "units si", "atom_style sphere", "boundary f f f", "newton off", "comm_modify vel yes",
        "read_data data.pack",
        f"neighbor {_f(law['skin'])} bin", "neigh_modify delay 0 every 1 check yes",
        f"pair_style gran/hooke/history {_f(kn)} {_f(kt)} {_f(law['gamma_n_pair'])} 0.0 {_f(law['mu_pair'])} 0",
        "pair_coeff * *",
        f"timestep {_f(law['dt'])}",
        f"fix grav all gravity {_f(gmag)} vector {gdir}",
    ]
    for k, (style, a, b, mu) in enumerate(_wall_args(law["walls"])):
        inp.append(f"fix wall{k} all wall/gran hooke/history {_f(kn)} {_f(kt)} {_f(law['gamma_n_wall'])} 0.0 "
                   f"{_f(mu)} 0 {style} {a} {b}")
    inp += [
        "fix integ all nve/sphere",
        "compute erot all erotate/sphere",
        "variable zcm equal xcm(all,z)",
        "thermo_style custom step atoms ke c_erot v_zcm",
        "thermo_modify norm no lost error",
        f"thermo {max(1, settle)}",
        f"run {settle}",
        f"thermo {max(1, steps)}",
    ] + [f"run {steps}"] * max(1, repeat)
    path = folder / "in.pack"
    path.write_text("\n".join(inp) + "\n")
    return path


def parse_log(text: str, timed: int = 1) -> dict:
    """Timing of the last `timed` runs (the fastest counts), their neighbour
    builds and the final thermo row."""
    loops = LOOP_RE.findall(text)
    if not loops:
        raise RuntimeError("no 'Loop time' line in the LAMMPS output:\n" + text[-2000:])
    runs = loops[-timed:]
    t, procs, steps, atoms = min(runs, key=lambda r: float(r[0]))
    neigh = NEIGH_RE.findall(text)
    rows = []
    head = None
    for line in text.splitlines():
        parts = line.split()
        if parts[:2] == ["Step", "Atoms"]:
            head = parts
            continue
        if head and len(parts) == len(head):
            try:
                rows.append([float(p) for p in parts])
            except ValueError:
                head = None
        elif head:
            head = None
    last = rows[-1] if rows else [float("nan")] * 5
    return dict(loop_s=float(t), loop_s_runs=[float(r[0]) for r in runs],
                procs=int(procs), steps=int(steps), atoms=int(atoms),
                neighbor_builds=sum(int(b) for b in neigh[-timed:]) if neigh else None,   # all timed runs
                ke_translation=last[2], ke_rotation=last[3], z_mean=last[4])


def run_lammps(n: int, steps: int, settle: int, procs: int = 1, lmp: str | None = None,
               workdir=None, timeout: float = 1800, repeat: int = 1) -> dict:
    """Run the reference on `procs` MPI processes; returns the timing,
    particle-steps per second of the timed run and the final state."""
    lmp = lmp or lammps_binary()
    if lmp is None:
        raise FileNotFoundError("lmp not found (Debian package lammps)")
    tmp = None
    if workdir is None:
        tmp = tempfile.TemporaryDirectory(prefix="ticeboom_lammps_")
        workdir = tmp.name
    try:
        inp = write_inputs(n, workdir, steps, settle, repeat=repeat)
        cmd = [lmp, "-in", inp.name, "-log", "none", "-nocite"]
        env = dict(os.environ)
        if procs > 1:
            mpirun = shutil.which("mpirun")
            if mpirun is None:
                raise FileNotFoundError("mpirun not found: LAMMPS on several processes needs MPI")
            cmd = [mpirun, "--oversubscribe", "--bind-to", "none", "--mca", "mpi_yield_when_idle", "1",
                   "-np", str(procs)] + cmd
            env.update(OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1",
                       OMPI_MCA_btl_vader_single_copy_mechanism="none", OMP_NUM_THREADS="1")
        t0 = time.perf_counter()
        out = subprocess.run(cmd, cwd=workdir, capture_output=True, text=True, env=env, timeout=timeout)
        wall = time.perf_counter() - t0
        if out.returncode != 0:
            raise RuntimeError(f"{' '.join(cmd)} failed ({out.returncode}):\n{out.stdout[-2000:]}\n{out.stderr[-2000:]}")
        r = parse_log(out.stdout, timed=max(1, repeat))
        r.update(bodies=n, threads=procs, settle=settle, wall_s=wall,
                 particle_steps_per_s=r["atoms"] * r["steps"] / r["loop_s"] if r["loop_s"] > 0 else None,
                 command=" ".join(os.path.basename(c) if os.path.isabs(c) else c for c in cmd))
        return r
    finally:
        if tmp is not None:
            tmp.cleanup()
