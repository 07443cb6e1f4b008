"""Checkpoints: the full state of a run, written atomically, for an exact restart.

DIR/checkpoint.h5 holds

    /fields/<name>   every device field of the Simulation (engine state and
                     the static data it was built with), exactly as stored
    /host            the run driver's state (phase, feed queue, random
                     generator state, series rows so far, counters), pickled
                     into a byte array: an internal format, read back only by
                     the ticeboom version that wrote it
    attrs            ticeboom_version, source_hash (the code that wrote it:
                     provenance.source_hash), case_json (the parameters), step, time

A checkpoint resumes only under the code that wrote it (the same
source_hash) and for the same case (GROWABLE values may rise); force=True
resumes one written by other code, at the user's risk (`--force-resume`).

Writing goes to checkpoint.h5.tmp, is fsync'ed, then renamed over the old
checkpoint, so at every moment DIR/checkpoint.h5 is either the previous
complete checkpoint or the new complete one (POSIX rename is atomic).
"""
from __future__ import annotations

import json
import logging
import math
import os
import pickle
from dataclasses import replace
from io import BytesIO
from pathlib import Path

import h5py
import numpy as np

from ..errors import OutputError, SceneError
from ..io import provenance
from ..version import __version__

log = logging.getLogger(__name__)
NAME = "checkpoint.h5"


def write_checkpoint(path: Path, arrays: dict[str, np.ndarray], host: dict, case_json: dict, step: int,
                     time: float):
    """Atomically replace `path` with a checkpoint of `arrays` and `host`."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    try:
        with h5py.File(tmp, "w") as f:
            f.attrs.update(ticeboom_version=__version__, source_hash=provenance.source_hash(),
                           case_json=json.dumps(case_json, sort_keys=True), step=step, time=time)
            g = f.create_group("fields")
            for k, a in arrays.items():
                g.create_dataset(k, data=a, compression="lzf" if a.size > 1024 else None)
            f.create_dataset("host", data=np.frombuffer(pickle.dumps(host, protocol=5), np.uint8))
        with open(tmp, "rb+") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except OSError as e:
        tmp.unlink(missing_ok=True)
        raise OutputError(f"could not write the checkpoint {path}: {e}; the previous checkpoint is kept") from None


# The classes in /host (the run's RunState and its CoverExtent) under the
# module paths of a checkpoint written by the flat ticeboom package, which
# had no sub-packages: read back as the classes of ticeboom.flume.
FLAT_MODULES = {"ticeboom.run": "ticeboom.flume.run", "ticeboom.measure": "ticeboom.flume.measure"}


class _Unpickler(pickle.Unpickler):
    def find_class(self, module, name):
        return super().find_class(FLAT_MODULES.get(module, module), name)


# Keys added after checkpoints were first written, with the behaviour a run
# had before they existed where that is not their default.
LEGACY = {("numerics", "reuse_distance"): 0.0}


# Values that a resume may raise (never lower), because they change no
# result up to the point where the run stopped: the pair-list capacity (a run
# stopped by ContactOverflowError resumes with --set numerics.max_neighbours=N)
# the energy guard's threshold (a run stopped by a slow drift of the
# balance error resumes with --set numerics.energy_tolerance=0.1) and the
# length of Phase 2 (a jam still creeping when it would end).
GROWABLE = {("numerics", "max_neighbours"), ("numerics", "energy_tolerance"), ("run", "phase2_max")}


def _grown(saved: dict, now: dict) -> dict:
    """`saved` with each GROWABLE key that `now` raises set to the new value."""
    for t, k in GROWABLE:
        old, new = saved.get(t, {}).get(k), now.get(t, {}).get(k)
        if (type(old) is type(new) and isinstance(old, (int, float)) and not isinstance(old, bool)
                and new > old):
            saved[t][k] = new
    return saved


def saved_value(path: Path, table: str, key: str):
    """The value of table.key in the case a checkpoint was written for; None
    where there is no readable checkpoint or no such key."""
    try:
        with h5py.File(path, "r") as f:
            return json.loads(f.attrs["case_json"]).get(table, {}).get(key)
    except (OSError, KeyError, ValueError, AttributeError):
        return None


def with_defaults(saved: dict) -> dict:
    """A saved case with the keys (and tables) added since it was written set
    to the behaviour the run had (LEGACY, else the default): a checkpoint stays
    valid when a new key keeps that behaviour."""
    from .scenefile import Case, case_to_dict
    full = json.loads(json.dumps(case_to_dict(Case()), sort_keys=True))
    for t, v in full.items():
        if isinstance(v, dict) and isinstance(saved.get(t, {}), dict):
            old = {k: LEGACY.get((t, k), d) for k, d in v.items()}
            saved[t] = {**old, **saved.get(t, {})}
        elif t not in saved:                  # a top-level key added since
            saved[t] = v
    return saved


def read_checkpoint(path: Path, case_json: dict, force: bool = False) -> tuple[dict[str, np.ndarray], dict, int,
                                                                               float]:
    """(arrays, host, step, time) of a checkpoint written for the same case
    by the same code (module docstring); SceneError otherwise. force:
    accept a checkpoint of other code (a warning says so)."""
    path = Path(path)
    try:
        with h5py.File(path, "r") as f:
            version = str(f.attrs["ticeboom_version"])
            written_by = str(f.attrs.get("source_hash", "unknown"))
            saved = json.loads(f.attrs["case_json"])
            arrays = {k: np.asarray(f["fields"][k][()]) for k in f["fields"]}
            host = _Unpickler(BytesIO(f["host"][()].tobytes())).load()
            step, time = int(f.attrs["step"]), float(f.attrs["time"])
    except (OSError, KeyError) as e:
        raise SceneError("checkpoint", str(path), f"a readable checkpoint written by ticeboom ({e})") from None
    now_src = provenance.source_hash()
    if written_by != now_src:
        what = (f"the checkpoint was written by other code (ticeboom {version}, source {written_by}; this is "
                f"ticeboom {__version__}, source {now_src})")
        if not force:
            raise SceneError("checkpoint", str(path),
                             f"a checkpoint of this code: {what}, and the run may not continue as it would "
                             "have; add --force-resume to continue it under this code anyway "
                             "(force_resume=True), or --overwrite to start again")
        log.warning("%s; continuing under this code (--force-resume)", what)
    now = json.loads(json.dumps(case_json, sort_keys=True))
    saved = _grown(with_defaults(saved), now)
    if saved != now:
        diff = sorted(f"{t}.{k}" for t in now if isinstance(now[t], dict)
                      for k in now[t] if saved.get(t, {}).get(k) != now[t][k])
        diff += sorted(t for t in now if not isinstance(now[t], dict) and saved.get(t) != now[t])
        raise SceneError("checkpoint", str(path),
                         f"a checkpoint of the same scene: these values changed since it was written: "
                         f"{', '.join(diff) or 'the layout'}")
    return arrays, host, step, time


# ---------------------------------------------------------------- pair slots across a resume
GROW_TIMES = 4             # pair-slot growths a run may take (flume/run.py's module docstring)
MAX_SLOTS = 256            # the scene file's bound on numerics.max_neighbours


def grown_slots(now: int, needed: int) -> int:
    """Pair slots to continue with after a body needed `needed` of `now`."""
    return min(MAX_SLOTS, max(needed + 8, math.ceil(1.5 * now)))


def with_saved_slots(case, out: Path):
    """The case (scenefile.Case) with numerics.max_neighbours raised to its checkpoint's
    value where the run had grown its pair slots beyond the case's (more
    slots change no result, and the checkpoint's lists need them)."""
    saved = saved_value(Path(out) / NAME, "numerics", "max_neighbours")
    if isinstance(saved, int) and saved > case.numerics.max_neighbours:
        log.info("resuming with numerics.max_neighbours = %d, the slots the run had grown to", saved)
        case = replace(case, numerics=replace(case.numerics, max_neighbours=saved))
    return case
