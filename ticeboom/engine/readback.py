"""Read-back of a simulation for the host: the state, the touching
contacts and their forces, counts."""
import numpy as np


def rotate_z(q: np.ndarray) -> np.ndarray:
    """World image of body +z for unit quaternions (n, 4)."""
    w, x, y, z = q.T
    return np.stack([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)], axis=1)


class ReadBack:
    """What the host reads of a simulation (a part of Simulation)."""

    _STATE = ("body_x", "body_v", "body_q", "body_w", "body_f_drag", "body_active")

    def state(self) -> dict[str, np.ndarray]:
        """Current state as numpy arrays: x (n,3) [m] at step n, v (n,3)
        [m/s] and w (n,3) body-frame [rad/s] at step n-1/2, q (n,4), normal
        (n,3) world unit normal (disk axis), active (n,) bool, drag (n,3)
        the water drag force of the last force evaluation [N]. One copy
        kernel per element type (a FieldBlock), not one launch per field:
        a flume run reads it every output interval."""
        a = self._field_block(self._STATE).to_numpy()
        q = a["body_q"]
        return dict(x=a["body_x"], v=a["body_v"], q=q, w=a["body_w"], normal=rotate_z(q),
                    active=a["body_active"].astype(bool), drag=a["body_f_drag"])

    def contacts(self) -> dict[str, np.ndarray]:
        """Touching contacts of the last force evaluation.

        Body-body: pair_i, pair_j, pair_force (force on i from j [N]) and
        pair_point (contact point [m]). Static: static_body, static_id
        (index into static_names), static_force (force on the body [N]),
        static_point. Plus drag (n, 3): the water drag force on each body [N].
        (After an InstabilityError, pair_force and pair_point may be those
        of an earlier step: a launch of many steps stores them in its last.)"""
        dt = self.dt[None]
        x = self.body_x.to_numpy() - dt * self.body_v.to_numpy()     # positions at the force time
        cnt = self.pair_count.to_numpy()
        M = self.max_pairs
        used = (np.arange(M)[None, :] < cnt[:, None]) & (self.pair_delta.to_numpy() > 0)
        ii, kk = np.nonzero(used)
        pj = self.pair_j.to_numpy()[ii, kk]
        if self.spheres_only:       # the middle of the overlap on the line of centres (contact_point.contact_frame)
            d = x[ii] - x[pj]
            nrm = d / np.linalg.norm(d, axis=1)[:, None]
            arm = -(self.scene.R2[ii] - 0.5 * self.pair_delta.to_numpy()[ii, kk])[:, None] * nrm
        else:
            arm = self.pair_arm_a.to_numpy()[ii, kk]
        out = dict(pair_i=ii.astype(np.int32), pair_j=pj.astype(np.int32),
                   pair_force=self.pair_force.to_numpy()[ii, kk], pair_point=x[ii] + arm)
        bodies, ids, forces, points = [], [], [], []
        if self.n_planes:
            pd = self.plane_delta.to_numpy()
            pd[~self.active()] = 0.0
            b, p = np.nonzero(pd > 0)
            bodies.append(b), ids.append(p)
            forces.append(self.plane_force.to_numpy()[b, p]), points.append(self.plane_cp.to_numpy()[b, p])
        if self.n_segs:
            sc = self.spair_count.to_numpy()
            used = (np.arange(self.max_spairs)[None, :] < sc[:, None]) & (self.spair_delta.to_numpy() > 0)
            b, k = np.nonzero(used)
            bodies.append(b), ids.append(self.n_planes + self.spair_id.to_numpy()[b, k])
            forces.append(self.spair_force.to_numpy()[b, k]), points.append(self.spair_cp.to_numpy()[b, k])
        cat = lambda parts, shape: np.concatenate(parts) if parts else np.zeros(shape)  # noqa: E731
        out.update(static_body=cat(bodies, 0).astype(np.int32), static_id=cat(ids, 0).astype(np.int32),
                   static_force=cat(forces, (0, 3)), static_point=cat(points, (0, 3)),
                   drag=self.body_f_drag.to_numpy())
        return out

    def static_names(self) -> list[str]:
        return list(self.scene.static_names)

    def reuse_counts(self) -> tuple[int, int]:
        """(fresh, reused): body-body narrow-phase evaluations since the
        shortcut was last reset, computed afresh and taken from the resting-pair
        shortcut (both 0 when it is off)."""
        if not self.contact_cache:
            return 0, 0
        c = self.reuse_count.to_numpy().sum(axis=0)
        return int(c[0]), int(c[1])

    def contact_count(self) -> int:
        """Number of touching body-body pairs."""
        return int(np.count_nonzero(self._slots(self.pair_delta, self.pair_count) > 0))

    @staticmethod
    def _slots(field, count):
        """The used slots of a per-body slot field (n, M, ...), flattened: a
        list that shrank at a rebuild leaves stale values beyond its count."""
        a = field.to_numpy()
        used = np.arange(a.shape[1])[None, :] < count.to_numpy()[:, None]
        return a[used]
