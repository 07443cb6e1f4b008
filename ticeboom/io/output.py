"""run.h5: the record of a run (HDF5, h5py).

Layout (units in each dataset's `units` attribute):

    /                      attrs: ticeboom_version, scene_name, scene_toml (the
                           scene file text), case_json (all parameters), created;
                           the provenance record (ticeboom.io.provenance: source_hash,
                           git_revision, git_dirty, versions, arch, threads, host,
                           command, scene_hash, started_utc, finished_utc once
                           the run ends) and all of it as provenance_json
    /scene/                static data: body_kind (0 disk, 1 segment), R1, R2 [m],
                           material, mass [kg], floe_index, boom_index,
                           plane_point, plane_normal, seg_a, seg_b, seg_radius [m],
                           static_names, link_rest [m]; attrs channel length,
                           width, depth, boom_x, barrier_x [m], walls
    /series/               one row per series interval: time [s], phase (1, 2),
                           boom_force, wall_force, barrier_force, drag_force [N]
                           (x components), anchor_left, anchor_right (3) [N],
                           floes_active, floes_passed, mean_speed [m/s],
                           cover_edge, cover_length [m], energy_balance_error [-],
                           boom_heave [m] (highest log above its rest height;
                           NaN in rows written by a version without it)
    /snapshots/NNNNN/      attrs time [s], phase, label; x (n, 3) [m],
                           q (n, 4), v (n, 3) [m/s], w (n, 3) [rad/s] (angular
                           velocity in the body frame), active (n,); "key"
                           snapshots (end of Phase 1, end of run) also hold
                           contacts/: pair_i, pair_j, pair_force [N], pair_point [m],
                           static_body, static_id, static_force [N],
                           static_point [m], drag [N]; and probes/: x, y [m],
                           thickness [m]

The file is open only while it is written (RunWriter), so a run that
stops at any moment leaves a readable record up to its last write; the
root attribute `complete` is 1 once the summary is in. A resumed run
(--resume) continues the same file from its checkpoint.

Reading: `open_run(path)` opens a run.h5 without HDF5's file lock;
`run_h5_path` finds it in a run folder; `read_scene` gives the static data
(Scene), `select_snapshots` the snapshot groups by label and time,
`read_snapshot` one snapshot (Snapshot, with each body's contact load where
the snapshot holds contacts), `read_series` the series. The renderer, the
analyses and the tables read run.h5 through these.

Reading a run that is still going: open the file with
`open_run(path)` (h5py's `locking=False`), as every reader in ticeboom
does. A program that holds it open with HDF5's default lock (h5py.File(path,
"r"), HDFView) blocks the writer; the writer then keeps its series rows
in memory and writes them at its next chance, and waits up to LOCK_WAIT_S
for a snapshot or the summary before it stops with an error naming the
file. The run itself goes on either way.
"""
from __future__ import annotations

import json
import time
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np

from ..errors import OutputError, SceneError
from ..version import __version__

SERIES = {"time": "s", "phase": "-", "boom_force": "N", "wall_force": "N", "barrier_force": "N",
          "drag_force": "N", "floes_active": "-", "floes_passed": "-", "mean_speed": "m/s",
          "cover_edge": "m", "cover_length": "m", "energy_balance_error": "-", "boom_heave": "m"}
VECTORS = {"anchor_left": "N", "anchor_right": "N"}


_MISSING = (np.nan, np.full(3, np.nan))       # a row without the key (from a checkpoint of older code)
LOCK_WAIT_S = 60.0                            # s a snapshot or the summary waits for a reader's lock


def open_run(path) -> h5py.File:
    """run.h5 for reading without HDF5's file lock, so that a run still
    writing it is never blocked (module docstring)."""
    return h5py.File(path, "r", locking=False)


class _Locked(OutputError):
    """Another program holds run.h5 with HDF5's lock."""


def _is_lock_error(e: OSError) -> bool:
    m = str(e).lower()
    return "lock" in m and ("unavailable" in m or "errno = 11" in m or "errno = 35" in m)


def _add_series(f, rows: int):
    """Create the series datasets f lacks, `rows` rows of NaN."""
    for k, unit in [*SERIES.items(), *VECTORS.items()]:
        if f"series/{k}" in f:
            continue
        shape = (rows, 3) if k in VECTORS else (rows,)
        d = f.create_dataset(f"series/{k}", shape=shape, maxshape=(None,) + shape[1:], dtype="f8",
                             chunks=(1024,) + shape[1:], fillvalue=np.nan)
        d.attrs["units"] = unit


class RunWriter:
    """Appends series rows and snapshots to DIR/run.h5.

    Crash safety: the file is open only while it is written. Rows are kept
    in memory and written every `flush_s` seconds of wall time, before each
    snapshot and at close; each write opens the file, appends, and closes
    it, which leaves a complete HDF5 file on disk. A run killed at any other
    moment (SIGKILL, power loss after the OS wrote its cache) leaves a
    readable run.h5 holding everything up to the last write. The root
    attribute `complete` is 0 until the run's summary is written.
    """

    def __init__(self, path: Path, case_json: dict, scene_toml: str, scene_arrays: dict, scene_attrs: dict,
                 flush_s: float = 2.0, provenance: dict | None = None):
        """provenance: the run's record (ticeboom.io.provenance), root attributes (None: none)."""
        self.path = Path(path)
        self.flush_s = flush_s
        self.pending: list[dict] = []
        self.rows = 0
        self.snaps = 0
        with self._open("w") as f:
            f.attrs.update(ticeboom_version=__version__, scene_name=case_json.get("name", ""),
                           scene_toml=scene_toml, case_json=json.dumps(case_json),
                           created=time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), complete=0)
            f.attrs.update(_provenance_attrs(provenance))
            g = f.create_group("scene")
            for k, v in scene_arrays.items():
                if isinstance(v, list) and v and isinstance(v[0], str):
                    g.create_dataset(k, data=np.array(v, dtype=h5py.string_dtype()))
                else:
                    g.create_dataset(k, data=np.asarray(v))
            g.attrs.update(scene_attrs)
            _add_series(f, 0)
        self.last_flush = time.perf_counter()

    @classmethod
    def reopen(cls, path: Path, rows: int, snaps: int, flush_s: float = 2.0) -> "RunWriter":
        """Continue a run.h5 from a checkpoint that had written `rows` series
        rows and `snaps` snapshots: later rows and snapshots (written after
        the checkpoint) are dropped, so the resumed series has no gap and no
        overlap."""
        self = cls.__new__(cls)
        self.path, self.flush_s, self.pending = Path(path), flush_s, []
        self.rows, self.snaps = rows, snaps
        try:
            with self._open("a") as f:
                for k in f["series"]:
                    if f["series"][k].shape[0] < rows:
                        raise OutputError(f"{path} holds {f['series'][k].shape[0]} series rows, fewer than "
                                          f"the {rows} of the checkpoint: it is not this run's record")
                    f["series"][k].resize(rows, axis=0)
                _add_series(f, rows)         # a series this version records and the file's writer did not
                for k in list(f.get("snapshots", {})):
                    if int(k) >= snaps:
                        del f["snapshots"][k]
                for k in ("summary_json",):
                    if k in f.attrs:
                        del f.attrs[k]
                f.attrs["complete"] = 0
        except OutputError:
            raise
        except OSError as e:
            raise OutputError(f"{path} cannot be continued ({e}); run again with --overwrite") from None
        self.last_flush = time.perf_counter()
        return self

    @contextmanager
    def _open(self, mode: str = "a", wait_s: float | None = None):
        """The file for writing; while another program holds its lock, retry
        for wait_s seconds (default LOCK_WAIT_S), then raise _Locked."""
        wait_s = LOCK_WAIT_S if wait_s is None else wait_s
        t0 = time.perf_counter()
        pause = 0.05
        while True:
            try:
                f = h5py.File(self.path, mode)
                break
            except OSError as e:
                if _is_lock_error(e):
                    if time.perf_counter() - t0 < wait_s:
                        time.sleep(pause)
                        pause = min(2 * pause, 2.0)
                        continue
                    raise _Locked(f"cannot write {self.path}: another program holds it open with HDF5's file lock "
                                  f"(close it, or open the file with ticeboom.io.output.open_run / "
                                  f"h5py.File(path, 'r', locking=False)); waited {wait_s:.0f} s") from None
                raise OutputError(f"cannot open {self.path} for writing: {e}"
                                  f"{_SPACE_HINT if 'space' in str(e).lower() else ''}") from None
        try:
            yield f
        except OutputError:
            raise
        except OSError as e:
            raise OutputError(f"writing {self.path} failed ({e}); everything up to the previous write is kept"
                              f"{_SPACE_HINT if 'space' in str(e).lower() else ''}") from None
        finally:
            try:
                f.close()
            except Exception:                       # noqa: BLE001 - the write error above is the one to report
                pass

    def add_row(self, row: dict):
        self.pending.append(row)
        if time.perf_counter() - self.last_flush >= self.flush_s:
            try:
                self.flush(wait_s=0.0)
            except _Locked:                 # a reader holds the lock: the rows wait for the next flush
                self.last_flush = time.perf_counter()

    def flush(self, wait_s: float | None = None):
        """Write the buffered series rows."""
        if not self.pending:
            return
        with self._open(wait_s=wait_s) as f:
            n = self.rows + len(self.pending)
            for k in [*SERIES, *VECTORS]:
                d = f[f"series/{k}"]
                d.resize(n, axis=0)
                d[self.rows:n] = np.array([r.get(k, _MISSING[k in VECTORS]) for r in self.pending], dtype="f8")
        self.rows = n
        self.pending = []
        self.last_flush = time.perf_counter()

    def add_snapshot(self, t: float, phase: int, label: str, state: dict, contacts: dict | None = None,
                     probes: dict | None = None) -> str:
        self.flush()
        name = f"snapshots/{self.snaps:05d}"
        with self._open() as f:
            g = f.create_group(name)
            g.attrs.update(time=t, phase=phase, label=label)
            for k, unit in (("x", "m"), ("q", "-"), ("v", "m/s"), ("w", "rad/s")):
                if k not in state:                      # (w: a state without angular velocity)
                    continue
                d = g.create_dataset(k, data=state[k].astype(np.float32 if not contacts else np.float64),
                                     compression="gzip", compression_opts=4, shuffle=True)
                d.attrs["units"] = unit
            g.create_dataset("active", data=state["active"].astype(np.int8), compression="gzip")
            if contacts:
                c = g.create_group("contacts")
                for k, v in contacts.items():
                    d = c.create_dataset(k, data=v, compression="gzip", compression_opts=4)
                    d.attrs["units"] = "N" if "force" in k or k == "drag" else "m" if "point" in k else "-"
            if probes:
                p = g.create_group("probes")
                for k, v in probes.items():
                    p.create_dataset(k, data=v).attrs["units"] = "m"
        self.snaps += 1
        return name

    def close_after_error(self, summary: dict):
        """close() on the way out of a failed run: never hides the first error."""
        try:
            self.close(summary, complete=False)
        except OutputError as e:
            import sys
            sys.stderr.write(f"ticeboom: {e}\n")

    def close(self, summary: dict | None = None, complete: bool = True):
        """Write the remaining rows and the summary (complete: the run
        reached its end or was stopped cleanly)."""
        self.flush()
        if summary is not None:
            with self._open() as f:
                f.attrs["summary_json"] = json.dumps(summary)
                f.attrs["complete"] = int(complete)
                f.attrs.update(_provenance_attrs(summary.get("provenance")))


def _provenance_attrs(prov: dict | None) -> dict:
    """The provenance record as root attributes (provenance.as_attrs); {} without one."""
    if not prov:
        return {}
    from .provenance import as_attrs
    return as_attrs(prov)


_SPACE_HINT = ("; free some disk space and continue the run with --resume (the last checkpoint is intact)")


def read_series(path) -> dict[str, np.ndarray]:
    """All /series datasets of a run.h5 as numpy arrays."""
    with open_run(path) as f:
        return {k: f["series"][k][()] for k in f["series"]}


def snapshot_names(path) -> list[tuple[str, float, str]]:
    """(group name, time [s], label) of every snapshot, in order."""
    with open_run(path) as f:
        return _snapshots(f)


def _snapshots(f: h5py.File) -> list[tuple[str, float, str]]:
    return [(f"snapshots/{k}", float(f["snapshots"][k].attrs["time"]), str(f["snapshots"][k].attrs["label"]))
            for k in sorted(f["snapshots"])]


# ----------------------------------------------------------------------------- reading a run

@dataclass
class Scene:
    """Static data of a run (/scene). Lengths [m]."""
    length: float
    width: float
    depth: float
    boom_x: float
    barrier_x: float
    walls: str
    body_kind: np.ndarray       # (n,) 0 floe disk, 1 log segment
    R1: np.ndarray              # (n,) disk core radius / log core half-length
    R2: np.ndarray              # (n,) disk half-thickness / log radius
    floe_index: np.ndarray
    boom_index: np.ndarray
    plane_point: np.ndarray     # (p, 3)
    plane_normal: np.ndarray    # (p, 3)
    seg_a: np.ndarray           # (s, 3) static cylinder axis ends
    seg_b: np.ndarray
    seg_radius: np.ndarray      # (s,)
    static_names: list[str]
    length_scale: float = 1.0   # the case's Froude length ratio (fixed viewing lengths scale with it)


@dataclass
class Snapshot:
    """One /snapshots/NNNNN group. axis: rotated body +z (disk normal / log axis)."""
    name: str                   # "snapshots/00030"
    number: int                 # 30
    time: float                 # [s]
    phase: int
    label: str
    x: np.ndarray               # (n, 3) centres [m]
    v: np.ndarray               # (n, 3) [m/s]
    axis: np.ndarray            # (n, 3) unit vectors
    active: np.ndarray          # (n,) bool
    load: np.ndarray | None     # (n,) sum of contact force magnitudes [N]; None without contacts/


def run_h5_path(run_dir_or_h5) -> Path:
    """DIR/run.h5 or the given .h5 file; SceneError if it does not exist."""
    p = Path(run_dir_or_h5)
    h5 = p / "run.h5" if p.is_dir() else p
    if not h5.is_file():
        raise SceneError("run", str(run_dir_or_h5), "a run directory holding run.h5, or a run.h5 file")
    return h5


def _strings(a) -> list[str]:
    return [s.decode() if isinstance(s, bytes) else str(s) for s in a]


def read_scene(f: h5py.File) -> Scene:
    g = f["scene"]
    a = g.attrs
    arr = lambda k, shape: g[k][()] if k in g else np.zeros(shape)  # noqa: E731
    return Scene(length=float(a["length"]), width=float(a["width"]), depth=float(a["depth"]),
                 boom_x=float(a.get("boom_x", a["length"])), barrier_x=float(a.get("barrier_x", 0.0)),
                 walls=str(a.get("walls", "smooth")), body_kind=g["body_kind"][()].astype(int),
                 R1=g["R1"][()].astype(float), R2=g["R2"][()].astype(float),
                 floe_index=arr("floe_index", (0,)).astype(int), boom_index=arr("boom_index", (0,)).astype(int),
                 plane_point=arr("plane_point", (0, 3)), plane_normal=arr("plane_normal", (0, 3)),
                 seg_a=arr("seg_a", (0, 3)).reshape(-1, 3), seg_b=arr("seg_b", (0, 3)).reshape(-1, 3),
                 seg_radius=arr("seg_radius", (0,)).reshape(-1),
                 static_names=_strings(g["static_names"][()]) if "static_names" in g else [],
                 length_scale=_length_scale(f))


def _length_scale(f: h5py.File) -> float:
    try:
        return float(json.loads(f.attrs["case_json"]).get("length_scale", 1.0))
    except (KeyError, TypeError, ValueError):
        return 1.0


def rotate_z(q: np.ndarray) -> np.ndarray:
    """World direction of body +z for unit quaternions q (n, 4) = (w, x, y, z)."""
    w, x, y, z = np.asarray(q, float).T
    return np.stack([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)], axis=1)


def contact_load(contacts: h5py.Group, n: int) -> np.ndarray:
    """Per body: sum of |pair_force| over its body-body contacts (as i or j)
    plus |static_force| over its wall/bed/cylinder contacts [N]."""
    load = np.zeros(n)
    mag = np.linalg.norm(contacts["pair_force"][()].reshape(-1, 3), axis=1)
    np.add.at(load, contacts["pair_i"][()].astype(int), mag)
    np.add.at(load, contacts["pair_j"][()].astype(int), mag)
    if "static_body" in contacts and "static_force" in contacts:
        np.add.at(load, contacts["static_body"][()].astype(int),
                  np.linalg.norm(contacts["static_force"][()].reshape(-1, 3), axis=1))
    return load


def read_snapshot(f: h5py.File, name: str, with_load: bool = True) -> Snapshot:
    g = f[name]
    x = g["x"][()].astype(float)
    load = contact_load(g["contacts"], len(x)) if with_load and "contacts" in g else None
    return Snapshot(name=name, number=int(name.rsplit("/", 1)[-1]), time=float(g.attrs["time"]),
                    phase=int(g.attrs.get("phase", 0)), label=str(g.attrs.get("label", "")),
                    x=x, v=g["v"][()].astype(float), axis=rotate_z(g["q"][()]),
                    active=g["active"][()].astype(bool), load=load)


def select_snapshots(f: h5py.File, t_range=None, every: int = 1, labels=None) -> list[str]:
    """Snapshot group names, in order, with label in labels, time in t_range
    (t0, t1) [s] inclusive, then every `every`-th; SceneError when none is left."""
    if isinstance(every, bool) or not isinstance(every, (int, np.integer)) or every < 1:
        raise SceneError("every", every, "an integer >= 1")
    snaps = _snapshots(f) if "snapshots" in f else []
    if not snaps:
        raise SceneError("snapshots", 0, "a run.h5 with at least one snapshot")
    if labels is not None:
        labels = {labels} if isinstance(labels, str) else set(labels)
        snaps = [s for s in snaps if s[2] in labels]
        if not snaps:
            raise SceneError("labels", sorted(labels), f"labels present in the run: {_labels(f)}")
    if t_range is not None:
        try:
            t0, t1 = (float(t) for t in t_range)
        except (TypeError, ValueError):
            raise SceneError("t_range", t_range, "a pair (t0, t1) of times [s]") from None
        eps = 1e-9 * max(1.0, abs(t1))
        chosen = [s for s in snaps if t0 - eps <= s[1] <= t1 + eps]
        if not chosen:
            raise SceneError("t_range", t_range,
                             f"a range holding a snapshot: snapshots from t = {snaps[0][1]:g} s to {snaps[-1][1]:g} s")
        snaps = chosen
    return [s[0] for s in snaps[::every]]


def _labels(f) -> list[str]:
    return sorted({str(f["snapshots"][k].attrs["label"]) for k in f["snapshots"]})
