"""Evaluate the narrow phase on arrays of poses (for tests and diagnostics).

Not used by the step: it compiles the same ti.funcs into a small kernel so
the closest points can be checked against independent computations.
"""
import numpy as np
import taichi as ti

from . import geometry as geo
from .kinds import BodyKind


@ti.data_oriented
class GeometryProbe:
    """Closest points for n pose pairs. Kinds: 'disk-disk', 'disk-segment',
    'segment-segment', 'disk-plane'. For a disk: centre, unit normal, R1; for
    a segment: centre, unit axis, half-length; for a plane: point, normal."""

    KINDS = {"disk-disk": (BodyKind.DISK, BodyKind.DISK), "disk-segment": (BodyKind.DISK, BodyKind.SEGMENT),
             "segment-disk": (BodyKind.SEGMENT, BodyKind.DISK),
             "segment-segment": (BodyKind.SEGMENT, BodyKind.SEGMENT), "disk-plane": (BodyKind.DISK, -1)}

    def __init__(self, n: int):
        self.n = n
        V = lambda: ti.Vector.field(3, ti.f64, shape=n)  # noqa: E731
        self.ca, self.na, self.cb, self.nb, self.pa, self.pb, self.pc = V(), V(), V(), V(), V(), V(), V()
        self.Ra = ti.field(ti.f64, shape=n)
        self.Rb = ti.field(ti.f64, shape=n)
        self.flags = ti.Vector.field(3, ti.i32, shape=n)

    @ti.kernel
    def _run(self, ka: ti.i32, kb: ti.i32, tol: ti.f64):
        for i in range(self.n):
            if kb < 0:
                pa, pb, face, pc, sn, gc = geo.body_plane(ka, self.ca[i], self.na[i], self.Ra[i],
                                                         self.cb[i], self.nb[i], tol)
                self.pa[i] = pa
                self.pb[i] = pb
                self.pc[i] = pc
                self.flags[i] = ti.Vector([geo.on_rim(pa, self.ca[i], self.Ra[i]), 0, face])
            else:
                pa, pb, ea, eb, face, pc, sn, gc, w = geo.body_body(ka, self.ca[i], self.na[i], self.Ra[i], kb,
                                                                self.cb[i], self.nb[i], self.Rb[i], tol, True, geo.warm_none())
                self.pa[i] = pa
                self.pb[i] = pb
                self.pc[i] = pc
                self.flags[i] = ti.Vector([ea, eb, face])

    def closest(self, kind: str, ca, na, Ra, cb, nb, Rb=None, tol: float = 1e-4):
        """Returns dict(pa, pb, dist, edge_a, edge_b, face, pc) as numpy arrays."""
        ka, kb = self.KINDS[kind]
        self.ca.from_numpy(np.asarray(ca, float))
        self.na.from_numpy(np.asarray(na, float))
        self.Ra.from_numpy(np.broadcast_to(np.asarray(Ra, float), (self.n,)).copy())
        self.cb.from_numpy(np.asarray(cb, float))
        self.nb.from_numpy(np.asarray(nb, float))
        self.Rb.from_numpy(np.broadcast_to(np.asarray(0.0 if Rb is None else Rb, float), (self.n,)).copy())
        self._run(int(ka), int(kb), tol)
        pa, pb, fl = self.pa.to_numpy(), self.pb.to_numpy(), self.flags.to_numpy()
        return dict(pa=pa, pb=pb, dist=np.linalg.norm(pa - pb, axis=1), edge_a=fl[:, 0], edge_b=fl[:, 1],
                    face=fl[:, 2], pc=self.pc.to_numpy())
