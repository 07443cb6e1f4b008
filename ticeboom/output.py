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
                           cover_edge, cover_length [m], energy_balance_error [-]
    /snapshots/NNNNN/      attrs time [s], phase, label; x (n, 3) [m],
                           q (n, 4), v (n, 3) [m/s], active (n,); "key"
                           snapshots (end of Phase 1, end of run) also hold
                           contacts/: pair_i, pair_j, pair_force [N], pair_point [m],
                           static_body, static_id, static_force [N],
                           static_point [m], drag [N]; and probes/: x, y [m],
                           thickness [m]

The file is flushed after every snapshot so that a run that stops early
still leaves a readable record.
"""
from __future__ import annotations

import json
import time
from pathlib import Path

import h5py
import numpy as np

SERIES = {"time": "s", "phase": "-", "boom_force": "N", "wall_force": "N", "barrier_force": "N",
          "drag_force": "N", "floes_active": "-", "floes_passed": "-", "mean_speed": "m/s",
          "cover_edge": "m", "cover_length": "m", "energy_balance_error": "-"}
VECTORS = {"anchor_left": "N", "anchor_right": "N"}


class RunWriter:
    """Appends series rows and snapshots to DIR/run.h5."""

    def __init__(self, path: Path, case_json: dict, scene_toml: str, scene_arrays: dict, scene_attrs: dict):
        from . import __version__
        self.path = Path(path)
        self.f = h5py.File(self.path, "w")
        self.f.attrs.update(ticeboom_version=__version__, scene_name=case_json.get("name", ""),
                            scene_toml=scene_toml, case_json=json.dumps(case_json),
                            created=time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()))
        g = self.f.create_group("scene")
        for k, v in scene_arrays.items():
            if isinstance(v, list) and v and isinstance(v[0], str):
                g.create_dataset(k, data=np.array(v, dtype=h5py.string_dtype()))
            else:
                g.create_dataset(k, data=np.asarray(v))
        g.attrs.update(scene_attrs)
        for k, unit in [*SERIES.items(), *VECTORS.items()]:
            shape = (0, 3) if k in VECTORS else (0,)
            d = self.f.create_dataset(f"series/{k}", shape=shape, maxshape=(None,) + shape[1:], dtype="f8",
                                      chunks=(1024,) + shape[1:])
            d.attrs["units"] = unit
        self.rows = 0
        self.snaps = 0
        self.f.flush()

    def add_row(self, row: dict):
        for k in [*SERIES, *VECTORS]:
            d = self.f[f"series/{k}"]
            d.resize(self.rows + 1, axis=0)
            d[self.rows] = row[k]
        self.rows += 1

    def add_snapshot(self, t: float, phase: int, label: str, state: dict, contacts: dict | None = None,
                     probes: dict | None = None) -> str:
        name = f"snapshots/{self.snaps:05d}"
        g = self.f.create_group(name)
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
        self.f.flush()
        return name

    def close(self, summary: dict | None = None):
        if summary is not None:
            self.f.attrs["summary_json"] = json.dumps(summary)
        self.f.close()


def read_series(path) -> dict[str, np.ndarray]:
    """All /series datasets of a run.h5 as numpy arrays."""
    with h5py.File(path, "r") as f:
        return {k: f["series"][k][()] for k in f["series"]}


def snapshot_names(path) -> list[tuple[str, float, str]]:
    """(group name, time [s], label) of every snapshot, in order."""
    with h5py.File(path, "r") as f:
        return [(f"snapshots/{k}", float(f["snapshots"][k].attrs["time"]), str(f["snapshots"][k].attrs["label"]))
                for k in sorted(f["snapshots"])]
