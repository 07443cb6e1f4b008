"""Parameter sweeps on Dask: `ticeboom sweep SWEEP --out DIR` (issue 9).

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

Execution (`execute`, shared with `ticeboom table4`): every unfinished run
is submitted to a Dask cluster, by default a `distributed.LocalCluster` of
worker processes (one Dask thread each; workers x Taichi threads <= the
cores), or an existing scheduler (`--scheduler tcp://host:8786`; the run
folders must then be on a file system that the workers share). Each worker
process initialises Taichi once (`ticeboom.init` with the sweep's arch and
threads; a worker keeps that setting, and `TICEBOOM_THREADS` in a worker's
environment overrides the thread count). Results do not depend on the
thread count or on which worker ran a case (the engine is deterministic).

Fault tolerance: a finished run (summary.json complete) is skipped on a
rerun; a run that raised (other than a ticeboom error, which would repeat
identically) or whose worker died (os._exit, SIGKILL, out of memory) is
submitted again, up to `retries` more times, and resumes from its
checkpoint when `run_scene_file` supports `resume` (otherwise its partial
outputs are removed and it starts over). Every attempt appends a line to
DIR/<run_id>/sweep_attempts.txt, so the table's status says how many
retries a run needed; a run that never finished is listed as failed with
the last error, never left out.

Test-only hook: a file named `.ticeboom-test-kill-worker` in a run folder
makes the next attempt of that run, inside a Dask worker only, call
os._exit(1) before anything else (the file holds how many attempts to kill,
default 1, and is counted down; "checkpoint": the worker dies once the
run has written its first checkpoint, so the retry resumes from it). tests/test_sweep.py uses it to kill a
worker; nothing else creates that file.
"""
from __future__ import annotations

import csv
import inspect
import itertools
import json
import math
import os
import re
import shutil
import socket
import sys
import threading
import time
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import tomllib

from .errors import SceneError, TiceboomError

ATTEMPTS = "sweep_attempts.txt"
CASE_RECORD = "sweep_case.json"          # the case a run folder was made for (checked on reruns)
TEST_KILL_MARKER = ".ticeboom-test-kill-worker"
SWEEP_KEYS = ("scene", "name", "description", "seeds", "set", "parameters")
RANGE_KEYS = {"start", "stop", "num", "step"}
# summary keys shown in sweep.md (sweep.csv has every summary key)
MD_COLUMNS = ["boom_force_N", "wall_force_N", "H1_m", "H2_m", "length_m", "floe_count", "boom_held",
              "stop_reason", "wall_time_s"]
PARTIAL_OUTPUTS = ("run.h5", "summary.json", "summary.json.tmp", "forces.png", "checkpoint.h5",
                   "checkpoint.h5.tmp")


# ------------------------------------------------------------------ sweep files
@dataclass(frozen=True)
class Task:
    """One run: a scene file, its overrides and its output folder."""
    run_id: str
    scene: str
    out: str
    overrides: dict
    values: dict = field(default_factory=dict)     # the varied values (sweep columns)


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
    from .scenefile import TABLES, Case, _types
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
    (`--set`) join the file's [set] for every run."""
    path = Path(path)
    src = str(path)
    if not path.is_file():
        raise SceneError("sweep", src, "an existing .toml sweep file")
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
    from .flume import build_flume
    from .scenefile import load_case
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


# ------------------------------------------------------------------ one run, in a worker
class SweepTaskError(Exception):
    """A ticeboom error raised in a worker, carried back as text (picklable;
    such errors repeat identically and are not retried)."""


def summary_complete(out) -> dict | None:
    """The summary of a finished run, or None (absent, partial, interrupted)."""
    try:
        s = json.loads((Path(out) / "summary.json").read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(s, dict) or "boom_force_N" not in s or "stop_reason" not in s:
        return None
    if "complete" in s:
        return s if s["complete"] else None
    r = str(s["stop_reason"])
    return None if r.startswith("interrupted") or r == "error" else s


def attempts_of(out) -> int:
    try:
        return len((Path(out) / ATTEMPTS).read_text().splitlines())
    except OSError:
        return 0


def _in_dask_worker() -> bool:
    try:
        from distributed import get_worker
        get_worker()
        return True
    except (ImportError, ValueError):
        return False


def _test_hook(out: Path):
    """Test-only (see the module docstring): kill this worker process."""
    m = out / TEST_KILL_MARKER
    if m.is_file() and _in_dask_worker():
        try:
            n = int(m.read_text().strip() or "1")
        except ValueError:
            n = 1 if m.read_text().strip() != "checkpoint" else 0
        text = m.read_text().strip()
        if text == "checkpoint":            # die in the middle of the run, once its first checkpoint is written
            m.unlink()

            def watch():
                while not (out / "checkpoint.h5").exists():
                    time.sleep(0.01)
                os._exit(1)
            threading.Thread(target=watch, daemon=True).start()
            return
        if n <= 1:
            m.unlink()
        else:
            m.write_text(str(n - 1))
        os._exit(1)


def init_worker(arch: str = "cpu", threads: int = 1) -> str:
    """Initialise Taichi in this process (once; later calls keep the first setting)."""
    from . import init
    env = os.environ.get("TICEBOOM_THREADS")
    try:
        return init(arch, threads=int(env) if env else (threads or None))
    except TiceboomError as e:
        raise SweepTaskError(f"{type(e).__name__}: {e}") from None


def run_task(scene: str, out: str, overrides: dict, arch: str = "cpu", threads: int = 1) -> dict:
    """Run one case into `out` (the function the workers execute)."""
    out = Path(out)
    done = summary_complete(out)
    if done is not None:                # finished already (e.g. recomputed after its worker died): no new attempt
        return done
    out.mkdir(parents=True, exist_ok=True)
    resumed = " (resumed from its checkpoint)" if (out / "checkpoint.h5").is_file() else ""
    with open(out / ATTEMPTS, "a") as f:
        f.write(f"{time.strftime('%Y-%m-%dT%H:%M:%S')} {socket.gethostname()} pid {os.getpid()}{resumed}\n")
    _test_hook(out)
    init_worker(arch, threads)
    from .run import run_scene_file
    kw = dict(progress=False, render_final=False)
    if "resume" in inspect.signature(run_scene_file).parameters:
        kw["resume"] = True                       # continue from a checkpoint, or start fresh
    else:
        for n in PARTIAL_OUTPUTS:
            (out / n).unlink(missing_ok=True)
        shutil.rmtree(out / "frames", ignore_errors=True)
    try:
        return run_scene_file(scene, out, overrides, **kw)
    except TiceboomError as e:
        raise SweepTaskError(f"{type(e).__name__}: {e}") from None


# ------------------------------------------------------------------ the cluster
def default_workers(threads: int, arch: str = "cpu", n_tasks: int | None = None) -> int:
    """Worker processes so that workers x Taichi threads <= the cores (one for a GPU)."""
    n = max(1, (os.cpu_count() or 1) // max(1, threads)) if arch == "cpu" else 1
    return max(1, min(n, n_tasks)) if n_tasks else n


@contextmanager
def cluster_client(scheduler: str | None = None, workers: int | None = None, threads: int = 1,
                   arch: str = "cpu", n_tasks: int | None = None, quiet: bool = False):
    """A distributed.Client: on `scheduler`, or on a new LocalCluster of
    worker processes (one Dask thread each)."""
    import logging

    import dask
    from distributed import Client, LocalCluster
    if scheduler:
        client = Client(scheduler, timeout="30s")
        try:
            yield client
        finally:
            client.close()
        return
    cpu = os.cpu_count() or 1
    if workers is None:
        workers = default_workers(threads, arch, n_tasks)
    elif workers < 1:
        raise SceneError("--workers", workers, ">= 1")
    elif arch == "cpu" and workers * threads > cpu and not quiet:
        sys.stderr.write(f"ticeboom: warning: {workers} workers x {threads} threads > {cpu} cores\n")
    # a dead worker's task fails at once (our loop retries it and counts the attempt);
    # one task at a time per worker, so a dying worker takes only its own run with it
    with dask.config.set({"distributed.scheduler.allowed-failures": 0,
                          "distributed.scheduler.worker-saturation": 1.0}):
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None,
                               silence_logs=logging.CRITICAL)
        client = Client(cluster)
    try:
        yield client
    finally:
        client.close()
        cluster.close()


def prepare_workers(client, arch: str, threads: int):
    """Initialise Taichi on every worker now (and check the backend there):
    a missing backend is a SceneError before any run starts."""
    from distributed import wait
    workers = list(client.scheduler_info()["workers"])
    futs = [client.submit(init_worker, arch, threads, workers=[w], allow_other_workers=False, pure=False,
                          key=f"ticeboom-init-{i}-{time.time_ns()}") for i, w in enumerate(workers)]
    wait(futs)
    for f in futs:
        if f.status == "error":
            e = f.exception()
            raise SceneError("arch", arch, f"a working backend on every worker ({e})")


# ------------------------------------------------------------------ the loop
@dataclass
class Outcome:
    status: str                     # done | retried n | failed: message | not run
    attempts: int = 0               # attempts made by this invocation
    skipped: bool = False           # finished before this invocation
    summary: dict | None = None


def case_record(t: Task) -> dict:
    from .scenefile import case_to_dict, load_case
    return json.loads(json.dumps({"scene": t.scene, "case": case_to_dict(load_case(t.scene, t.overrides))}))


def _first_diff(a, b, key=""):
    """The first (key, a, b) that differs; keys only one side has (a newer
    ticeboom's new scene keys) are not compared."""
    if isinstance(a, dict) and isinstance(b, dict):
        for k in [k for k in a if k in b]:
            d = _first_diff(a[k], b[k], f"{key}.{k}" if key else k)
            if d:
                return d
        return None
    return None if a == b else (key, a, b)


def check_records(tasks: list[Task]) -> dict[str, dict]:
    """A run folder made for another case (an edited sweep or scene, other
    --set values) is refused, never skipped or resumed as if it matched.
    Returns the record of each task."""
    recs = {}
    for t in tasks:
        rec = recs[t.run_id] = case_record(t)
        try:
            old = json.loads((Path(t.out) / CASE_RECORD).read_text())
        except (OSError, ValueError):
            continue                                   # a new folder, or one from before records
        d = _first_diff(old.get("case", {}), rec["case"])
        if d:
            raise SceneError("--out", t.out, f"a run folder for this run's case: it was made with {d[0]} = {d[1]!r}, "
                             f"this sweep has {d[2]!r} (use another --out, or remove the folder)")
    return recs


def execute(tasks: list[Task], client, retries: int = 2, arch: str = "cpu", threads: int = 1,
            progress: bool = True, log=sys.stderr) -> dict[str, Outcome]:
    """Run the unfinished tasks on the client's workers; retry crashes and
    dead workers up to `retries` times. Returns an Outcome per run_id."""
    from distributed import as_completed
    if retries < 0:
        raise SceneError("--retries", retries, ">= 0")
    outcome: dict[str, Outcome] = {}
    todo = []
    recs = check_records(tasks)
    for t in tasks:
        s = summary_complete(t.out)
        if s is not None:
            n = attempts_of(t.out)
            outcome[t.run_id] = Outcome("done" if n <= 1 else f"retried {n - 1}", 0, True, s)
        else:
            todo.append(t)
    if progress and outcome:
        log.write(f"sweep: {len(outcome)} of {len(tasks)} runs finished before, skipped\n")
    if not todo:
        return outcome
    for t in todo:
        Path(t.out).mkdir(parents=True, exist_ok=True)
        (Path(t.out) / CASE_RECORD).write_text(json.dumps(recs[t.run_id], indent=1))
    before = {t.run_id: attempts_of(t.out) for t in todo}
    futures = {}
    ac = as_completed()
    stamp = time.time_ns()

    def submit(t: Task, n: int):
        f = client.submit(run_task, t.scene, t.out, t.overrides, arch, threads, pure=False,
                          key=f"ticeboom-run-{t.run_id}-{n}-{stamp}")
        futures[f] = (t, n)
        ac.add(f)

    for t in todo:
        submit(t, 0)
    done = 0
    t0 = time.perf_counter()
    try:
        for f in ac:
            t, n = futures.pop(f)
            made = attempts_of(t.out) - before[t.run_id]
            if f.status == "finished":
                summary = f.result()
                outcome[t.run_id] = Outcome("done" if made <= 1 else f"retried {made - 1}", made, False, summary)
                done += 1
                if progress:
                    log.write(f"sweep: [{done}/{len(todo)}] {t.run_id}: {summary.get('stop_reason', '')} "
                              f"({time.perf_counter() - t0:.0f} s)\n")
            else:
                e = f.exception()
                msg = f"{type(e).__name__}: {e}".replace("\n", " ")
                if type(e).__name__ == "KilledWorker":
                    msg = "KilledWorker: the worker process died while running it"
                repeatable = isinstance(e, SweepTaskError)
                # a submission can fail without an attempt (its worker died before starting it)
                if not repeatable and made <= retries and n < 2 * (retries + 1):
                    if progress:
                        log.write(f"sweep: {t.run_id}: {msg}; retrying\n")
                    submit(t, n + 1)
                else:
                    outcome[t.run_id] = Outcome(f"failed: {str(e) if repeatable else msg}", made, False, None)
                    done += 1
                    if progress:
                        log.write(f"sweep: [{done}/{len(todo)}] {t.run_id}: FAILED {msg}\n")
            f.release()
    except KeyboardInterrupt:
        for f in list(futures):
            f.cancel()
        raise
    return outcome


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
        row.update({k: v for k, v in (s or {}).items() if k not in row})   # (the summary's seed is the varied one)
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
              progress: bool = True) -> list[dict]:
    """Run (unless collect_only) every combination and return the table rows."""
    tasks = sweep.tasks(out)
    outcome = None
    if not collect_only:
        check_records(tasks)                    # before a cluster starts
    if not collect_only and any(summary_complete(t.out) is None for t in tasks):
        if client is not None:
            outcome = execute(tasks, client, retries, arch, threads, progress)
        else:
            n_todo = sum(summary_complete(t.out) is None for t in tasks)
            with cluster_client(scheduler, workers, threads, arch, n_todo, quiet=not progress) as c:
                prepare_workers(c, arch, threads)
                outcome = execute(tasks, c, retries, arch, threads, progress)
    elif not collect_only:
        outcome = execute(tasks, None, retries, arch, threads, progress)     # all finished: all skipped
    return collect(sweep, out, outcome)


def main(args) -> int:
    from .run import parse_overrides
    sweep = load_sweep(args.sweep, parse_overrides(args.set))
    params = list(sweep.parameters)
    plots = [parse_plot(p, params) for p in (args.plot or [])]
    # Taichi threads per worker: the option, else numerics.threads of the base scene / [set], else 1
    from .scenefile import load_case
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
