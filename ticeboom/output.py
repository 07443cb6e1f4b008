"""run.h5: the record of a run (HDF5, h5py).

Layout (units in each dataset's `units` attribute):

    /                      attrs: ticeboom_version, scene_name, scene_toml (the
                           scene file text), case_json (all parameters), created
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
                           q (n, 4), v (n, 3) [m/s], active (n,); "key"
                           snapshots (end of Phase 1, end of run) also hold
                           contacts/: pair_i, pair_j, pair_force [N], pair_point [m],
                           static_body, static_id, static_force [N],
                           static_point [m], drag [N]; and probes/: x, y [m],
                           thickness [m]

The file is open only while it is written (RunWriter), so a run that
stops at any moment leaves a readable record up to its last write; the
root attribute `complete` is 1 once the summary is in. A resumed run
(--resume) continues the same file from its checkpoint.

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
from pathlib import Path

import h5py
import numpy as np

from .errors import OutputError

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
                 flush_s: float = 2.0):
        from . import __version__
        self.path = Path(path)
        self.flush_s = flush_s
        self.pending: list[dict] = []
        self.rows = 0
        self.snaps = 0
        with self._open("w") as f:
            f.attrs.update(ticeboom_version=__version__, scene_name=case_json.get("name", ""),
                           scene_toml=scene_toml, case_json=json.dumps(case_json),
                           created=time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), complete=0)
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
                                  f"(close it, or open the file with ticeboom.output.open_run / "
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
            for k, unit in (("x", "m"), ("q", "-"), ("v", "m/s")):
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


_SPACE_HINT = ("; free some disk space and continue the run with --resume (the last checkpoint is intact)")


def read_series(path) -> dict[str, np.ndarray]:
    """All /series datasets of a run.h5 as numpy arrays."""
    with open_run(path) as f:
        return {k: f["series"][k][()] for k in f["series"]}


def snapshot_names(path) -> list[tuple[str, float, str]]:
    """(group name, time [s], label) of every snapshot, in order."""
    with open_run(path) as f:
        return [(f"snapshots/{k}", float(f["snapshots"][k].attrs["time"]), str(f["snapshots"][k].attrs["label"]))
                for k in sorted(f["snapshots"])]
