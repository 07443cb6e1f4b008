"""The feed and the settings a run changes: bodies brought into and taken
out of the run, planes switched, the water's drag coefficient and speed,
the time step."""
import numpy as np

from ..errors import SceneError
from .readback import rotate_z


class Feed:
    """Host calls that change the scene during a run (a part of Simulation)."""

    # the fields a feed and a removal read and write, each as one block (FieldBlock)
    _FEED = ("body_x", "body_v", "body_q", "body_w", "body_a", "body_alpha", "body_active")
    _DROP = ("body_x", "body_v", "body_a", "body_w", "body_e_buoy", "plane_delta", "spair_delta",
             "body_active", "body_sec")

    def _check_indices(self, idx, want_active: int, act: np.ndarray) -> np.ndarray:
        """idx as ints, after checking that each is a body whose body_active
        (act, as read) is want_active."""
        idx = np.atleast_1d(np.asarray(idx))
        if idx.dtype.kind not in "iu" or np.any(idx < 0) or np.any(idx >= self.n):
            raise SceneError("bodies", idx.tolist()[:8], f"integer indices in [0, {self.n})")
        bad = idx[act[idx] != want_active]
        if len(bad):
            raise SceneError("bodies", bad.tolist()[:8], "waiting (inactive) bodies" if want_active == 0
                             else "bodies in the run (active)")
        return idx.astype(int)

    def activate(self, idx, x, v=None, q=None, w=None):
        """Bring waiting bodies into the run (a feed): centres x (k, 3) [m],
        velocities v (k, 3) [m/s] (default 0), orientations q (k, 4)
        (default flat), body-frame angular velocities w (k, 3) [rad/s]. The
        caller places them clear of other bodies. Their stored energy is
        booked as brought in, so the energy balance stays closed."""
        names = self._FEED + (("body_epoch",) if self.contact_cache else ())
        block = self._field_block(names)
        f = block.to_numpy()                  # one copy kernel per element type each way, not one per field
        idx = self._check_indices(idx, 0, f["body_active"])
        k = len(idx)
        x = np.asarray(x, float).reshape(k, 3)
        v = np.zeros((k, 3)) if v is None else np.asarray(v, float).reshape(k, 3)
        q = np.tile([1.0, 0, 0, 0], (k, 1)) if q is None else np.asarray(q, float).reshape(k, 4)
        w = np.zeros((k, 3)) if w is None else np.asarray(w, float).reshape(k, 3)
        if not all(np.all(np.isfinite(a)) for a in (x, v, q, w)):
            raise SceneError("activate", "non-finite entries", "finite x, v, q, w")
        q = q / np.linalg.norm(q, axis=1)[:, None]
        for name, val in (("body_x", x), ("body_v", v), ("body_q", q), ("body_w", w),
                          ("body_a", 0.0), ("body_alpha", 0.0), ("body_active", 1)):
            f[name][idx] = val
        if self.contact_cache:
            f["body_epoch"][idx] += 1       # moved by the host: none of their pair geometry is reused
        block.from_numpy(f)
        self._update_derived()
        sc = self.scene
        e = (0.5 * sc.mass[idx] * np.sum(v * v, 1) + 0.5 * np.sum(sc.inertia[idx] * w * w, 1)
             - sc.mass[idx] * (x @ sc.gravity) + self._host_buoyancy_energy(idx, x, rotate_z(q)))
        self._exchanged += float(e.sum())
        self._rebuild()

    def deactivate(self, idx):
        """Take bodies out of the run (e.g. ice that left the channel). Their
        stored energy is booked as taken out."""
        block = self._field_block(self._DROP)
        f = block.to_numpy()
        idx = self._check_indices(idx, 1, f["body_active"])
        sc, dt = self.scene, self.dt[None]
        v = f["body_v"][idx] - 0.5 * dt * f["body_a"][idx]
        x = f["body_x"][idx] - dt * f["body_v"][idx]
        w = f["body_w"][idx]
        e = (0.5 * sc.mass[idx] * np.sum(v * v, 1) + 0.5 * np.sum(sc.inertia[idx] * w * w, 1)
             - sc.mass[idx] * (x @ sc.gravity) + f["body_e_buoy"][idx])
        self._exchanged -= float(e.sum())
        for name, val in (("body_e_buoy", 0.0), ("plane_delta", 0.0), ("spair_delta", 0.0),
                          ("body_active", 0), ("body_sec", -1)):
            f[name][idx] = val
        block.from_numpy(f)
        self._rebuild()

    def _host_buoyancy_energy(self, idx, x, normal):
        """-rho_w g V_sub z_b [J] for bodies idx at x with unit normals, from
        the same tables (BuoyancyTable.lookup: the kernel's bilinear rule)."""
        out = np.zeros(len(idx))
        if not self.has_buoyancy:
            return out
        rho, g = self.scene.water.rho, -self.scene.gravity[2]
        nz = np.minimum(np.abs(normal[:, 2]), 1.0)          # the kernel flips a floe upside down
        for k, i in enumerate(idx):
            vsub, bt, bn = self._tables[self._body_shape[i]].lookup(x[k, 2], np.arccos(nz[k]))
            zb = x[k, 2] - bt * np.sqrt(1.0 - nz[k] ** 2) + bn * nz[k]
            out[k] = -rho * g * vsub * zb
        return out

    def active(self) -> np.ndarray:
        """Boolean (n,): bodies in the run."""
        return self.body_active.to_numpy().astype(bool)

    def set_plane_active(self, name: str, active: bool):
        """Switch a plane (e.g. the temporary barrier) on or off."""
        names = self.scene.static_names[:self.n_planes]
        if name not in names:
            raise SceneError("plane", name, f"one of {names}")
        self.plane_active[names.index(name)] = int(bool(active))

    def set_water(self, cd: float | None = None, vw: float | None = None):
        """Change the drag coefficient Cd [-] and water speed V_w [m/s] during
        a run (the paper's two phases)."""
        if not self.has_water:
            raise SceneError("water", None, "the scene has no water (SceneBuilder.set_water)")
        if cd is not None:
            if not (np.isfinite(cd) and cd >= 0):
                raise SceneError("water.cd", cd, ">= 0")
            self.cd[None] = cd
        if vw is not None:
            if not np.isfinite(vw):
                raise SceneError("water.vw", vw, "a finite speed in m/s")
            self.vw[None] = vw

    def set_dt(self, dt: float):
        if not dt > 0:
            raise SceneError("dt", dt, "> 0 s")
        self.dt[None] = dt
        self._update_derived()            # the predicted motion depends on dt
