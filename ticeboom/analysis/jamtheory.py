"""Ice-jam theory from an equilibrium snapshot (paper Eqs. 6-9, Table 5,
Figs. 8-9; docs/physics.md, "Ice-jam theory").

Input: the "end of run" snapshot of a run.h5 (positions, every contact force
with its point, the water drag on each floe, the thickness probes).

* Control volumes (CVs) two floe diameters long tile the jam from its
  upstream end (the cover edge) to its head; with floes of several sizes
  the diameter is D50, the median diameter of the floes in the run.
* f [N/m]: the longitudinal force carried through the cover per unit width:
  at a cross-section x = s, the sum of the x-forces that the floes upstream
  of s exert on floes downstream of it (pair contacts whose centres lie on
  both sides), divided by w; a CV's f is the mean over five sections in it.
* f_n [N/m]: the transverse force on the walls per unit length of one wall:
  |F_y| summed over the wall and cylinder contacts in the CV, over 2 x CV
  length; f_t [N/m] likewise with the x-force on the walls (for rough walls
  all x-force on the cylinders counts, as in the paper).
* K1 = f_n / f, mu = f_t / f_n, mu1 = f_t / f, each as the ratio of the
  jam-averaged numerator and denominator; Eq. 7:
  f* = (1 - exp(-2 mu1 x*)) / (2 mu1), f*_max = 1/(2 mu1), and x*_max where
  f* reaches 90 % of it, ln(10)/(2 mu1); f* = f/(tau w), x* = x/w,
  tau = rho_w Cd2 Vw2^2 / 2.
* Fig. 8: the running integral from the jam's upstream end (to the last
  floe) of the under-ice drag on the floes minus the wall shear, divided by
  tau w^2; at rest its end value is the boom's load.
* Fig. 9: probed thickness averaged per metre from the boom, with Eq. 9,
  f = (1/2)(1-n) rho_i g (1 - rho_i/rho_w) (1+K1)/(1-K1) H^2, solved for H
  with f from Fig. 8 (n = 0.5).
"""
from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from ..errors import SceneError
from ..flume.measure import COVER_BIN, cover_extent
from ..io.output import open_run
from ..model.materials import RHO_ICE, RHO_WATER


@dataclass
class JamTheory:
    tau_Pa: float
    width_m: float
    edge_x_m: float
    head_x_m: float
    boom_x_m: float
    cv_length_m: float
    cv_x0_m: list           # upstream end of each CV [m]
    f_N_m: list
    fn_N_m: list
    ft_N_m: list
    K1: float
    mu: float
    mu1: float
    f_max_star: float
    x_max_star: float
    fig8_x_star: list
    fig8_f_star: list
    fig9_x_from_boom_m: list
    fig9_H_m: list
    fig9_H_theory_m: list
    porosity: float

    def to_json(self) -> str:
        return json.dumps(asdict(self), indent=1)


def equilibrium_snapshot(path) -> dict:
    """Arrays of the run's last snapshot holding contacts (the equilibrium)."""
    path = Path(path)
    if path.is_dir():
        path = path / "run.h5"
    if not path.is_file():
        raise SceneError("run", str(path), "a run.h5 written by `ticeboom run`")
    with open_run(path) as f:
        keys = [k for k in sorted(f["snapshots"]) if "contacts" in f["snapshots"][k]]
        if not keys:
            raise SceneError("run", str(path), "a run with an 'end of run' snapshot (the run did not finish)")
        g = f["snapshots"][keys[-1]]
        d = {k: g[k][()] for k in ("x", "active")}
        d.update({k: g["contacts"][k][()] for k in g["contacts"]})
        d.update({f"probe_{k}": g["probes"][k][()] for k in g["probes"]} if "probes" in g else {})
        sc = f["scene"]
        d["static_names"] = [s.decode() if isinstance(s, bytes) else str(s) for s in sc["static_names"][()]]
        d["floe_index"] = sc["floe_index"][()]
        d["R1"], d["R2"] = sc["R1"][()].astype(float), sc["R2"][()].astype(float)      # (bodies,) [m]
        d["attrs"] = dict(sc.attrs)
        d["case"] = json.loads(f.attrs["case_json"])
        d["label"] = str(g.attrs["label"])
    return d


def section_force(x, pair_i, pair_j, pair_force, s: float) -> float:
    """x-force [N] that the ice upstream of x = s exerts on the ice downstream."""
    xi, xj = x[pair_i, 0], x[pair_j, 0]
    down_j = (xi < s) & (xj >= s)           # force on j from i = -pair_force
    down_i = (xj < s) & (xi >= s)           # force on i from j = pair_force
    return float(-pair_force[down_j, 0].sum() + pair_force[down_i, 0].sum())


def analyze(path, porosity: float = 0.5) -> JamTheory:
    d = equilibrium_snapshot(path)
    case, at = d["case"], d["attrs"]
    w = float(at["width"])
    tau = 0.5 * RHO_WATER * case["water"]["cd2"] * case["water"]["vw2"] ** 2
    floes = np.zeros(len(d["x"]), bool)
    floes[d["floe_index"]] = True
    act = floes & d["active"].astype(bool)
    x = d["x"]
    rho = (d["R1"] + d["R2"])[act]          # bounding radius of each floe in the run [m]
    ext = cover_extent(x[act], rho, w, bin_m=COVER_BIN * case.get("length_scale", 1.0))
    if not np.isfinite(ext.edge_x):
        raise SceneError("run", str(path), "a snapshot with an ice cover")
    cv = 2.0 * float(np.median(2.0 * rho))  # two floe diameters (D50)
    n_cv = max(1, int(math.floor((ext.head_x - ext.edge_x) / cv)))
    x0 = ext.edge_x + cv * np.arange(n_cv)
    walls = np.array([n.startswith(("wall_", "cyl_")) for n in d["static_names"]])
    on_wall = walls[d["static_id"]]
    wp, wf = d["static_point"][on_wall], d["static_force"][on_wall]     # force on the ice
    f, fn, ft = [], [], []
    for a in x0:
        secs = a + cv * (np.arange(5) + 0.5) / 5
        f.append(np.mean([section_force(x, d["pair_i"], d["pair_j"], d["pair_force"], s) for s in secs]) / w)
        inside = (wp[:, 0] >= a) & (wp[:, 0] < a + cv)
        fn.append(np.abs(wf[inside, 1]).sum() / (2 * cv))
        ft.append(-wf[inside, 0].sum() / (2 * cv))          # x-force on the walls
    f, fn, ft = np.array(f), np.array(fn), np.array(ft)
    K1 = float(fn.mean() / f.mean())
    mu = float(ft.mean() / fn.mean())
    mu1 = float(ft.mean() / f.mean())
    # Fig. 8: running integral of drag minus wall shear from the upstream end
    # (to the most downstream floe: the boom's sag holds ice beyond the dense head)
    grid = np.linspace(ext.edge_x, max(ext.head_x, float((x[act, 0] + rho).max())), 200)
    drag_x, pos = d["drag"][act, 0], x[act, 0]
    # wall forces are counted at the centre of the floe they act on, as the drag is:
    # at rest the ice upstream of a section (by centres) is then exactly in balance
    # with the contacts that cross it (the section force)
    wc = x[d["static_body"][on_wall], 0]
    F = np.array([drag_x[pos <= g].sum() + wf[wc <= g, 0].sum() for g in grid])
    x_star = (grid - ext.edge_x) / w
    f_star = F / (tau * w * w)
    # Fig. 9: probed thickness per metre from the boom, and Eq. 9
    boom = float(at["boom_x"])
    px, th = d.get("probe_x", np.zeros(0)), d.get("probe_thickness", np.zeros(0))
    ok = np.isfinite(th)
    xb = px[ok] - boom
    bins = np.floor(xb).astype(int)
    centres, H, Ht = [], [], []
    coef = 0.5 * (1 - porosity) * RHO_ICE * 9.81 * (1 - RHO_ICE / RHO_WATER) * (1 + K1) / (1 - K1) \
        if 0 < K1 < 1 else float("nan")
    for b in np.unique(bins):
        m = bins == b
        xc = b + 0.5
        centres.append(float(xc))
        H.append(float(th[ok][m].mean()))
        fx = np.interp(boom + xc, grid, F) / w
        Ht.append(float(math.sqrt(max(fx, 0.0) / coef)) if coef == coef else float("nan"))
    return JamTheory(
        tau_Pa=tau, width_m=w, edge_x_m=ext.edge_x, head_x_m=ext.head_x, boom_x_m=boom, cv_length_m=cv,
        cv_x0_m=x0.tolist(), f_N_m=f.tolist(), fn_N_m=fn.tolist(), ft_N_m=ft.tolist(), K1=K1, mu=mu, mu1=mu1,
        f_max_star=1.0 / (2 * mu1) if mu1 > 0 else float("inf"),
        x_max_star=math.log(10.0) / (2 * mu1) if mu1 > 0 else float("inf"),
        fig8_x_star=x_star.tolist(), fig8_f_star=f_star.tolist(), fig9_x_from_boom_m=centres, fig9_H_m=H,
        fig9_H_theory_m=Ht, porosity=porosity)


def eq7(x_star, mu1):
    """Eq. 7: f* = (1 - exp(-2 mu1 x*)) / (2 mu1); f* = x* for mu1 = 0
    (frictionless walls: the boom holds all the drag)."""
    x_star = np.asarray(x_star, dtype=float)
    if abs(mu1) < 1e-12:
        return x_star
    return -np.expm1(-2.0 * mu1 * x_star) / (2.0 * mu1)


def _save(fig, ax, xlabel: str, ylabel: str, title: str, path: Path):
    """Label, legend, grid, write the PNG and close the figure."""
    import matplotlib.pyplot as plt
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def plot(j: JamTheory, out: Path, title: str = ""):
    """fig8.png (f* against x* with Eq. 7) and fig9.png (thickness with Eq. 9)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(6.5, 3.8), dpi=120)
    ax.plot(j.fig8_x_star, j.fig8_f_star, "k", lw=1.2, label="drag - wall shear, integrated")
    xs = np.linspace(0, max(j.fig8_x_star), 200)
    ax.plot(xs, eq7(xs, j.mu1), "tab:red", ls="--", lw=1, label=f"Eq. 7, mu1 = {j.mu1:.3f}")
    _save(fig, ax, "x* = x / w (from the upstream end of the jam)", "f* = f / (tau w)", title, out / "fig8.png")
    fig, ax = plt.subplots(figsize=(6.5, 3.8), dpi=120)
    ax.bar(j.fig9_x_from_boom_m, np.array(j.fig9_H_m) * 1e3, width=1.0, color="k", label="probed, per metre")
    ax.plot(j.fig9_x_from_boom_m, np.array(j.fig9_H_theory_m) * 1e3, "tab:red", lw=1.2,
            label=f"Eq. 9, n = {j.porosity}, K1 = {j.K1:.2f}")
    _save(fig, ax, "x from the boom [m]", "thickness [mm]", title, out / "fig9.png")


def analyze_run(path, out=None) -> JamTheory:
    """Analyze a run folder (or run.h5): writes jam_theory.json, fig8.png, fig9.png next to it."""
    path = Path(path)
    j = analyze(path)
    out = Path(out) if out else (path if path.is_dir() else path.parent)
    out.mkdir(parents=True, exist_ok=True)
    (out / "jam_theory.json").write_text(j.to_json())
    plot(j, out, title=_run_title(path))
    return j


def _run_title(path: Path) -> str:
    """"case, seed k" from the run's summary.json, else the run folder's path."""
    run_dir = path if path.is_dir() else path.parent
    try:
        s = json.loads((run_dir / "summary.json").read_text())
        return f"{s['scene']}, seed {s['seed']}"
    except (OSError, ValueError, KeyError):
        return str(run_dir)


def analysis_of(run_dir: Path) -> JamTheory:
    """The jam theory of a finished run: from its run.h5 (analyze_run, which
    rewrites jam_theory.json and the figures), or, where only the small
    results were kept, from its jam_theory.json."""
    if (run_dir / "run.h5").is_file():
        return analyze_run(run_dir)
    kept = run_dir / "jam_theory.json"
    if kept.is_file():
        return JamTheory(**json.loads(kept.read_text()))
    raise SceneError("run", str(run_dir), "a run folder with run.h5 or jam_theory.json")


def table5_main(args) -> int:
    """`ticeboom table5`: jam theory of every finished crrel_* run in --runs,
    beside the paper's Table 5 -> table5.csv/.md in --out (default: the
    first --runs folder)."""
    import csv
    import sys

    from .paper_data import TABLE5
    from .table4 import physics_changes
    roots = [Path(r) for r in (args.runs if isinstance(args.runs, (list, tuple)) else [args.runs])]
    from ..flume.scenefile import scenes_dir
    scenes = Path(getattr(args, "scenes", None) or scenes_dir())   # labels: what a run differs in from these files
    rows = [dict(r, source="paper", seed="", changed="") for r in TABLE5]
    failed = []                                  # finished runs whose boom failed: no equilibrium
    for d in [d for root in roots for d in sorted(root.glob("crrel_*/seed*"))]:
        if not (d / "summary.json").is_file():
            continue
        summ = json.loads((d / "summary.json").read_text())
        if not summ.get("boom_held"):
            if summ.get("stop_reason") == "boom failed":
                ch = physics_changes(d, scenes / f"{d.parent.name}.toml")
                failed.append(f"{d.parent.name} seed {summ['seed']}" + (f" ({ch})" if ch else ""))
            continue
        j = analysis_of(d)
        q = int(d.parent.name.rsplit("_q", 1)[1]) / 1000
        rows.append(dict(discharge=q, walls=summ["walls"], source="ticeboom", seed=summ["seed"], K1=j.K1, mu=j.mu,
                         mu1=j.mu1, f_max=j.f_max_star, x_max=j.x_max_star,
                         changed=physics_changes(d, scenes / f"{d.parent.name}.toml")))
    rows.sort(key=lambda r: (r["walls"], r["discharge"], r["source"] != "paper", str(r["seed"])))
    out = Path(args.out) if getattr(args, "out", None) else roots[0]
    out.mkdir(parents=True, exist_ok=True)
    cols = ["discharge", "walls", "source", "seed", "changed", "K1", "mu", "mu1", "f_max", "x_max"]
    head = dict(zip(cols, ["discharge", "walls", "source", "seed", "changed", "K1", "mu", "mu1", "f_star_max",
                           "x_star_max"]))
    with open(out / "table5.csv", "w", newline="") as f:
        wr = csv.writer(f)
        wr.writerow([head[k] for k in cols])
        for r in rows:
            wr.writerow([f"{r[k]:.4g}" if isinstance(r[k], float) else r[k] for k in cols])
    cmd = "ticeboom table5 " + " ".join(sys.argv[2:])
    lines = ["# Table 5: ice-jam theory parameters", "", f"Produced by `{cmd.strip()}` from the equilibrium "
             "snapshots of the runs (ticeboom/analysis/jamtheory.py explains each quantity).", "",
             "| Q (m^3/s) | walls | source | seed | changed | K1 = f_n/f | mu = f_t/f_n | mu1 = f_t/f | f*_max | x*_max |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['discharge']:.3f} | {r['walls']} | {r['source']} | {r['seed']} | {r['changed']} | "
                     f"{r['K1']:.3f} | {r['mu']:.3f} | "
                     f"{r['mu1']:.3f} | {r['f_max']:.2f} | {r['x_max']:.2f} |")
    if failed:
        lines += ["", "Not analysed, because the boom failed (ice passed it, so the jam never came to rest): "
                  + ", ".join(failed) + "."]
    (out / "table5.md").write_text("\n".join(lines) + "\n")
    print((out / "table5.md").read_text())
    return 0
