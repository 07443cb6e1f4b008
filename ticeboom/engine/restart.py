"""The state of a simulation for an exact restart (full_state, restore).

A state carries its format (FORMAT_VERSION); restore refuses another.
"""
import numpy as np

from ..errors import SceneError

FORMAT_VERSION = 1       # of full_state(); restore() accepts this one only


class Restart:
    """full_state and restore (a part of Simulation)."""

    _HOST = ("step_count", "time", "_E0", "_ke_max", "_exchanged", "rebuild_count")

    def full_state(self) -> tuple[dict[str, np.ndarray], dict]:
        """Everything the next step depends on, for an exact restart: every
        device field (positions, velocities, orientations, angular
        velocities, accelerations, contact lists and their tangential
        history, drag-section sums, water and plane settings, energy
        accumulators) as numpy arrays, and the host counters (step, time,
        energy reference, and the state's format, FORMAT_VERSION).
        restore() puts it back bit for bit.
        The pair forces and arms kept for the host (contacts) are those of
        the last step; a slot beyond its body's pair count is unused, and is
        given as 0 there, as is its overlap (a launch of many steps writes
        them in its last step only: contacts.body_contacts,
        spheres.sphere_pairs), so the state does not depend on how the
        steps were launched."""
        arrays = self._field_block(tuple(self._fields())).to_numpy()
        live = np.arange(self.max_pairs)[None, :] < arrays["pair_count"][:, None]
        for k in ("pair_force", "pair_arm_a", "pair_delta"):
            if arrays[k].shape[:2] == live.shape:
                arrays[k][~live] = 0.0
        return arrays, {**{k: getattr(self, k) for k in self._HOST}, "format": FORMAT_VERSION}

    def restore(self, arrays: dict[str, np.ndarray], host: dict):
        """Put back a full_state() of a simulation built from the same scene.
        A state of another format than FORMAT_VERSION (host["format"]) is
        refused, never migrated. Two differences from this simulation are
        taken: a state without the resting-pair shortcut's fields
        (_REUSE_FIELDS) restores with the shortcut reset, and one with fewer
        pair slots per body (numerics.max_neighbours raised on resume) is
        padded."""
        fmt = host.get("format")
        if fmt != FORMAT_VERSION:
            raise SceneError("checkpoint.format", fmt,
                             f"state format {FORMAT_VERSION}, the only one this ticeboom version restores "
                             f"(a state of another format is not converted: run it again from its scene)")
        fields = self._fields()
        block = self._field_block(tuple(fields))
        shapes = {k: lay[2] + lay[3] for k, lay in block.layout.items()}     # as to_numpy's arrays
        arrays = dict(arrays)
        missing = set(fields) - set(arrays)
        missing_reuse = bool(missing) and missing <= set(self._REUSE_FIELDS) and set(arrays) <= set(fields)
        if missing_reuse:        # a state without the resting-pair shortcut's data: start it afresh
            fields = {k: f for k, f in fields.items() if k in arrays}
        if set(arrays) != set(fields):
            raise SceneError("checkpoint", sorted(set(arrays) ^ set(fields))[:5],
                             "the fields of a simulation built from the same scene and ticeboom version")
        for k, f in fields.items():
            a, shape = arrays[k], shapes[k]
            if a.shape != shape and self._slot_grown(a.shape, shape):
                # numerics.max_neighbours raised on resume: slots beyond a body's
                # pair count are unused (the next rebuild fills them), so the
                # lists, their history and their shortcut data are kept and padded
                if k == "rev_ref":         # owner * slots + slot (neighbours.build_lists): re-encode
                    a = (a // a.shape[1]) * shape[1] + a % a.shape[1]
                arrays[k] = np.pad(a, [(0, b - c) for b, c in zip(shape, a.shape)])
            elif a.shape != shape:
                raise SceneError(f"checkpoint.{k}", a.shape,
                                 f"shape {shape}: a simulation built from the same scene")
        (self._field_block(tuple(fields)) if missing_reuse else block).from_numpy(arrays)
        self._update_derived()
        for k in self._HOST:
            setattr(self, k, host[k])
        if missing_reuse:
            self.reuse[None] = self.scene.numerics.reuse_distance
            self._reset_reuse()

    def _slot_grown(self, old: tuple, new: tuple) -> bool:
        """True if a field of shape `old` is a pair-slot field (bodies x slots
        x ...) of a run with fewer slots per body than this one."""
        return (len(old) == len(new) >= 2 and old[0] == new[0] == self.n and new[1] == self.max_pairs
                and old[1] < new[1] and old[2:] == new[2:])
