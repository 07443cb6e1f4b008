"""Parameter sweeps on Dask: `ticeboom sweep SWEEP --out DIR`.

A sweep file is TOML: a base scene plus the values to vary; every
combination (the Cartesian product, seeds as replicates) is one run.

    scene = "../quick_rough.toml"        # base scene, relative to this file (required)
    name = "quick_vw2"                   # optional (default: the file's stem)
    description = "..."                  # optional
    seeds = [1, 2]                       # replicates: a list or {start, stop, step}; optional
    [set]                                # fixed overrides for every run (the keys of --set)
    "run.phase2_max" = 30.0
    [parameters]                         # the varied keys, in this order in the run names
    "water.vw2" = [0.18, 0.215]                     # a list of values
    "boom.sag" = {start = 0.43, stop = 0.53, num = 3}   # or a range: num (ends included) ...
    "water.cd2" = {start = 0.05, stop = 0.08, step = 0.01}  # ... or step (stop included if on the grid)

Keys are the dotted scene keys of `ticeboom run --set` ("water.vw2",
"channel.walls", "seed"); a nested TOML table ([parameters.water] vw2 = ...)
means the same. The sweep file is validated like a scene file (SceneError
naming the file, the key, the value and what is allowed; unknown keys are
errors), and every combination's case is validated with
`scenefile.load_case` before anything runs.

Each run writes DIR/<run_id>/ (run.h5, summary.json, forces.png, as
`ticeboom run --no-render` does) with run_id built from the varied values,
e.g. `water.vw2=0.15_seed=2` (characters other than letters, digits and
`._=+-` become `-`). The sweep then writes DIR/sweep.csv and DIR/sweep.md:
the varied values, a status (done / retried n / failed: message / not run),
the attempts made by this invocation and the summary numbers; `--plot
OUTPUT:PARAM` draws DIR/plot_<OUTPUT>_vs_<PARAM>.png.

The runs go through ticeboom.tools.cluster (`execute`, shared with `ticeboom
table4`): a Dask cluster of worker processes or an existing scheduler; a
finished run is skipped on a rerun, a crashed run or a dead worker's run is
retried and resumes from its checkpoint (that module's docstring). The
runner's entry points (Task, execute, cluster_client, prepare_workers,
check_records, summary_complete, CASE_RECORD) are also importable from here.
"""
from __future__ import annotations

import csv
import itertools
import json
import math
import re
import sys
from dataclasses import dataclass
from pathlib import Path

import tomllib

from ..errors import SceneError
from .cluster import (
    Outcome,
    Task,
    attempts_of,
    check_records,
    cluster_client,
    execute,
    prepare_workers,
    summary_complete,
)

SWEEP_KEYS = ("scene", "name", "description", "seeds", "set", "parameters")
RANGE_KEYS = {"start", "stop", "num", "step"}
# summary keys shown in sweep.md (sweep.csv has every summary key)
MD_COLUMNS = ["boom_force_N", "wall_force_N", "H1_m", "H2_m", "length_m", "floe_count", "boom_held",
              "stop_reason", "wall_time_s"]


# ------------------------------------------------------------------ sweep files
@dataclass
class Sweep:
    path: Path
    name: str
    description: str
    scene: Path
    parameters: dict            # key -> list of values (seed last, if any)
    fixed: dict                 # [set]
    combos: list                # list of {key: value}, in run order

    def tasks(self, out) -> list[Task]:
        out = Path(out).resolve()
        return [Task(run_id_of(v), str(self.scene), str(out / run_id_of(v)), {**self.fixed, **v}, dict(v))
                for v in self.combos]


def _scene_keys() -> dict:
    from ..flume.scenefile import TABLES, Case, _types
    keys = {k: t for k, t in _types(Case).items()}
    for tab, cls in TABLES.items():
        keys.update({f"{tab}.{k}": t for k, t in _types(cls).items()})
    return keys


def _flatten(d: dict, prefix: str, src: str, what: str) -> dict:
    """{"water": {"vw2": [...]}} -> {"water.vw2": [...]}; a range table stays a leaf."""
    out = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict) and not (set(v) & RANGE_KEYS and what == "parameters"):
            out.update(_flatten(v, key + ".", src, what))
        else:
            out[key] = v
    return out


def _clean(x: float) -> float:
    return float(f"{x:.12g}")


def _values(key: str, spec, src: str, integer: bool = False) -> list:
    """A list, or a range table {start, stop, num} / {start, stop, step}."""
    field_ = key
    if isinstance(spec, dict):
        extra = set(spec) - RANGE_KEYS
        if extra or not {"start", "stop"} <= set(spec) or ("num" in spec) == ("step" in spec):
            raise SceneError(field_, spec, "a list of values, or a range {start, stop, num} or {start, stop, step}",
                             src)
        for k in ("start", "stop", "step"):
            if k in spec and (isinstance(spec[k], bool) or not isinstance(spec[k], (int, float))
                              or not math.isfinite(spec[k])):
                raise SceneError(f"{field_}.{k}", spec[k], "a finite number", src)
        a, b = spec["start"], spec["stop"]
        if "num" in spec:
            n = spec["num"]
            if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= 100_000:
                raise SceneError(f"{field_}.num", n, "an integer from 1 to 100000", src)
            vals = [_clean(a)] if n == 1 else [_clean(a + (b - a) * i / (n - 1)) for i in range(n)]
        else:
            s = spec["step"]
            if s == 0 or (b - a) * s < 0:
                raise SceneError(f"{field_}.step", s, f"nonzero, with the sign of stop - start ({b} - {a})", src)
            n = int(math.floor((b - a) / s + 1e-9)) + 1
            if n > 100_000:
                raise SceneError(f"{field_}.step", s, "at most 100000 values", src)
            vals = [_clean(a + i * s) for i in range(n)]
        if integer or all(isinstance(x, int) for x in (a, b, spec.get("step", 1))) and "step" in spec:
            if any(v != int(v) for v in vals):
                raise SceneError(field_, spec, "integer values", src)
            vals = [int(v) for v in vals]
        return vals
    if not isinstance(spec, list) or not spec:
        raise SceneError(field_, spec, "a non-empty list of values, or a range {start, stop, num|step}", src)
    for v in spec:
        if isinstance(v, (dict, list)):
            raise SceneError(field_, v, "a number, string or boolean in the list", src)
    if len({json.dumps(v) for v in spec}) != len(spec):
        raise SceneError(field_, spec, "distinct values", src)
    return list(spec)


def load_sweep(path, overrides: dict | None = None) -> Sweep:
    """Read and validate a sweep file and every case it makes; overrides
    (`--set`) join the file's [set] for every run. path: a file, or a
    built-in sweep's name ("sweeps/quick_vw2", scenefile.resolve_scene)."""
    from ..flume.scenefile import resolve_scene
    src = str(path)
    try:
        path = resolve_scene(path)
    except SceneError:
        raise SceneError("sweep", src, "an existing .toml sweep file or a built-in sweep (`ticeboom scenes` "
                         "lists them)") from None
    try:
        d = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as e:
        raise SceneError("sweep", src, f"valid TOML ({e})") from None
    for k, v in d.items():
        if k not in SWEEP_KEYS:
            raise SceneError(k, v, "a known key: " + ", ".join(SWEEP_KEYS), src)
    if "scene" not in d:
        raise SceneError("scene", None, "the base scene file (a path relative to the sweep file), e.g. "
                         "scene = \"../quick_rough.toml\"", src)
    if not isinstance(d["scene"], str):
        raise SceneError("scene", d["scene"], "a path (a string)", src)
    scene = (path.parent / d["scene"]).resolve()
    if not scene.is_file():
        raise SceneError("scene", d["scene"], f"an existing scene file (looked for {scene})", src)
    for k in ("name", "description"):
        if k in d and not isinstance(d[k], str):
            raise SceneError(k, d[k], "a string", src)
    name = d.get("name", path.stem)
    known = _scene_keys()
    fixed = {}
    if "set" in d:
        if not isinstance(d["set"], dict):
            raise SceneError("set", d["set"], "a table of scene keys and values", src)
        fixed = _flatten(d["set"], "", src, "set")
        for k in fixed:
            if k not in known:
                raise SceneError(f"set.{k}", fixed[k], "a scene key such as water.vw2 or seed", src)
    for k, v in (overrides or {}).items():
        if k not in known:
            raise SceneError(f"--set {k}", v, "a scene key such as water.vw2 or seed")
        fixed[k] = v
    params = {}
    if "parameters" in d:
        if not isinstance(d["parameters"], dict):
            raise SceneError("parameters", d["parameters"], "a table of scene keys and values to vary", src)
        for k, spec in _flatten(d["parameters"], "", src, "parameters").items():
            if k not in known:
                raise SceneError(f"parameters.{k}", spec, "a scene key such as water.vw2, channel.walls or seed "
                                 "(quote dotted keys: \"water.vw2\" = [...])", src)
            if k in fixed:
                raise SceneError(f"parameters.{k}", spec, f"a key not also fixed in [set] or --set ({k} = "
                                 f"{fixed[k]!r})", src)
            params[k] = _values(f"parameters.{k}", spec, src, integer=known[k] is int)
    if "seeds" in d:
        if "seed" in params or "seed" in fixed:
            raise SceneError("seeds", d["seeds"], "either seeds or a seed in [parameters]/[set], not both", src)
        seeds = _values("seeds", d["seeds"], src, integer=True)
        if any(isinstance(s, bool) or not isinstance(s, int) or s < 0 for s in seeds):
            raise SceneError("seeds", d["seeds"], "integers >= 0", src)
        params["seed"] = seeds
    elif "seed" in params:                                      # replicates last in the run names
        params["seed"] = params.pop("seed")
    keys = list(params)
    combos = [dict(zip(keys, vals)) for vals in itertools.product(*params.values())] if keys else [{}]
    ids = [run_id_of(c) for c in combos]
    if len(set(ids)) != len(ids):
        dup = next(i for i in ids if ids.count(i) > 1)
        raise SceneError("parameters", dup, "values that give distinct run names", src)
    if "numerics.threads" in params:
        raise SceneError("parameters.numerics.threads", params["numerics.threads"],
                         "not a sweep parameter (a worker process keeps one Taichi thread count: use "
                         "--threads-per-worker, or numerics.threads in [set])", src)
    check_cases(scene, [{**fixed, **c} for c in combos], ids, src)
    return Sweep(path, name, d.get("description", ""), scene, params, fixed, combos)


def check_cases(scene, overrides: list[dict], ids: list[str], src: str | None = None):
    """Validate every case (the scene loader) and its flume geometry (the
    builder's checks, e.g. a boom sag too small for the logs; once per set of
    values apart from the seed) before anything runs."""
    from ..flume.flume import build_flume
    from ..flume.scenefile import load_case
    built = set()
    for o, rid in zip(overrides, ids):
        where = f" (run {rid}" + (f" of sweep {src})" if src else ")")
        try:
            case = load_case(scene, o)
            key = json.dumps({k: v for k, v in o.items() if k != "seed"}, sort_keys=True, default=str)
            if key not in built:
                build_flume(case)
                built.add(key)
        except SceneError as e:
            raise SceneError(e.field, e.value, f"{e.allowed}{where}", e.source or str(scene)) from None


def _fmt(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(_clean(v))
    return str(v)


def run_id_of(values: dict) -> str:
    """{"water.vw2": 0.15, "seed": 2} -> "water.vw2=0.15_seed=2" (safe as a folder name)."""
    if not values:
        return "base"
    s = "_".join(f"{k}={_fmt(v)}" for k, v in values.items())
    s = re.sub(r"[^A-Za-z0-9._=+\-]", "-", s)
    if len(s) > 150:                              # long names: a readable prefix and a stable hash
        import hashlib
        s = s[:130] + "-" + hashlib.sha1(s.encode()).hexdigest()[:12]
    return s


# ------------------------------------------------------------------ tables and plots
def collect(sweep: Sweep, out, outcome: dict[str, Outcome] | None = None) -> list[dict]:
    """One row per combination: run_id, varied values, status, attempts, summary."""
    rows = []
    for t in sweep.tasks(out):
        o = (outcome or {}).get(t.run_id)
        s = o.summary if o and o.summary is not None else summary_complete(t.out)
        if o is not None:
            status, attempts = o.status, o.attempts
        elif s is not None:                 # finished earlier: the retries it needed, from its attempt log
            n = attempts_of(t.out)
            status, attempts = ("done" if n <= 1 else f"retried {n - 1}"), 0
        else:
            status = "not run" if not Path(t.out).exists() else "not finished"
            attempts = 0
        row = dict(run_id=t.run_id, **t.values, status=status, attempts=attempts)
        row.update({k: v for k, v in (s or {}).items()          # (the summary's seed is the varied one;
                    if k not in row and not isinstance(v, dict)})  # provenance stays in summary.json)
        rows.append(row)
    return rows


def _cell(v) -> str:
    if isinstance(v, float):
        return f"{v:.6g}" if math.isfinite(v) else "nan"
    return "" if v is None else str(v)


def write_tables(rows: list[dict], out, params: list[str], title: str, command: str):
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    summ_keys = []
    for r in rows:
        summ_keys += [k for k in r if k not in summ_keys and k not in params and k not in
                      ("run_id", "status", "attempts")]
    cols = ["run_id", *params, "status", "attempts", *summ_keys]
    with open(out / "sweep.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=cols, extrasaction="ignore")
        w.writeheader()
        for r in rows:
            w.writerow({k: (repr(v) if isinstance(v, float) else v) for k, v in r.items()})
    md_cols = [*params, *[c for c in MD_COLUMNS if c not in params], "status"]
    lines = [f"# Sweep {title}", "", f"Produced by `{command}`; {len(rows)} runs, "
             f"{sum(r['status'] in ('done',) or r['status'].startswith('retried') for r in rows)} finished. "
             "Forces in N, lengths in m; every summary value is in sweep.csv.", "",
             "| " + " | ".join(md_cols) + " |", "|" + "---|" * len(md_cols)]
    for r in rows:
        lines.append("| " + " | ".join(_cell(r.get(c)).replace("|", "/") for c in md_cols) + " |")
    (out / "sweep.md").write_text("\n".join(lines) + "\n")
    return cols


def parse_plot(spec: str, params: list[str]) -> tuple[str, str]:
    output, sep, param = spec.partition(":")
    if not sep or not output or not param:
        raise SceneError("--plot", spec, "OUTPUT:PARAM, e.g. boom_force_N:water.vw2")
    if param not in params:
        raise SceneError("--plot", spec, "a varied parameter after the colon: " + ", ".join(params))
    return output, param


def plot(rows: list[dict], output: str, param: str, path) -> Path:
    """OUTPUT against PARAM: each finished run a point, the mean over replicates a line."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np
    ok = [r for r in rows if output in r and r["status"] != "not run" and not r["status"].startswith("failed")]
    if rows and not ok:
        raise SceneError("--plot", output, "a summary value of the finished runs, e.g. boom_force_N, H2_m")
    for r in ok:
        v = r[output]
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise SceneError("--plot", output, "a numeric summary value (boom_force_N, wall_force_N, H1_m, ...)")
    xs = [r[param] for r in ok]
    numeric = all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in xs)
    levels = sorted(set(xs), key=lambda x: (x if numeric else str(x)))
    pos = {lv: (float(lv) if numeric else i) for i, lv in enumerate(levels)}
    fig, ax = plt.subplots(figsize=(6, 4), dpi=120)
    ax.plot([pos[x] for x in xs], [float(r[output]) for r in ok], "o", alpha=0.6, label="runs")
    means = [float(np.mean([float(r[output]) for r in ok if r[param] == lv])) for lv in levels]
    ax.plot([pos[lv] for lv in levels], means, "-s", color="k", label="mean")
    if not numeric:
        ax.set_xticks(range(len(levels)), [str(lv) for lv in levels])
    ax.set_xlabel(param)
    ax.set_ylabel(output)
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path)
    plt.close(fig)
    return path


# ------------------------------------------------------------------ command line
def run_sweep(sweep: Sweep, out, client=None, scheduler: str | None = None, workers: int | None = None,
              threads: int = 1, retries: int = 2, arch: str = "cpu", collect_only: bool = False,
              progress: bool = True, before_run=None) -> list[dict]:
    """Run (unless collect_only) every combination and return the table rows.
    before_run: passed to execute (ticeboom.tools.cluster)."""
    tasks = sweep.tasks(out)
    outcome = None
    if not collect_only:
        check_records(tasks)                    # before a cluster starts
    if not collect_only and any(summary_complete(t.out) is None for t in tasks):
        if client is not None:
            outcome = execute(tasks, client, retries, arch, threads, progress, before_run=before_run)
        else:
            n_todo = sum(summary_complete(t.out) is None for t in tasks)
            with cluster_client(scheduler, workers, threads, arch, n_todo, quiet=not progress) as c:
                prepare_workers(c, arch, threads)
                outcome = execute(tasks, c, retries, arch, threads, progress, before_run=before_run)
    elif not collect_only:
        outcome = execute(tasks, None, retries, arch, threads, progress)     # all finished: all skipped
    return collect(sweep, out, outcome)


def main(args) -> int:
    from ..flume.scenefile import parse_overrides
    sweep = load_sweep(args.sweep, parse_overrides(args.set))
    params = list(sweep.parameters)
    plots = [parse_plot(p, params) for p in (args.plot or [])]
    # Taichi threads per worker: the option, else numerics.threads of the base scene / [set], else 1
    from ..flume.scenefile import load_case
    threads = args.threads_per_worker or args.threads or load_case(sweep.scene, sweep.fixed).numerics.threads or 1
    if threads < 1:
        raise SceneError("--threads-per-worker", threads, ">= 1")
    out = Path(args.out)
    rows = run_sweep(sweep, out, scheduler=args.scheduler, workers=args.workers, threads=threads,
                     retries=args.retries, arch=args.arch, collect_only=args.collect_only, progress=not args.quiet)
    cmd = "ticeboom sweep " + " ".join(sys.argv[2:]) if len(sys.argv) > 2 else "ticeboom sweep"
    write_tables(rows, out, params, sweep.name, cmd)
    for output, param in plots:
        p = plot(rows, output, param, out / f"plot_{re.sub(r'[^A-Za-z0-9._=+-]', '-', output)}_vs_"
                 f"{re.sub(r'[^A-Za-z0-9._=+-]', '-', param)}.png")
        if not args.quiet:
            sys.stderr.write(f"sweep: wrote {p}\n")
    print((out / "sweep.md").read_text())
    failed = [r for r in rows if r["status"].startswith("failed") or r["status"] in ("not run", "not finished")]
    if failed and not args.collect_only:
        sys.stderr.write(f"ticeboom: {len(failed)} of {len(rows)} runs did not finish (see {out / 'sweep.md'})\n")
        return 1
    return 0
