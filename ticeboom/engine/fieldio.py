"""Bulk copies between many Taichi fields and numpy arrays.

Taichi's Field.to_numpy and from_numpy compile a kernel for every field
they see (about 0.1 s each on a CPU), so reading or writing the 140 fields
of a simulation's state (Simulation.full_state, restore, a checkpoint)
one field at a time would compile 140 kernels each way: about 14 s for
the first checkpoint of a process, and twice as many for a resume's
restore (docs/performance.md, "Compile and start-up"). A
FieldBlock copies a fixed set of fields with one kernel per element type
(f64, i32, i64, ...), compiled the first time it is used: every field is
one loop of that kernel (serial on a CPU, parallel on a GPU), over a flat
buffer of that type, in numpy's row-major order. The values pass through
a buffer of the field's own type unchanged, so the arrays are those of
to_numpy bit for bit (from_numpy casts an array to the field's type, as
Field.from_numpy does).
"""
import numpy as np
import taichi as ti
from taichi.lang.field import ScalarField
from taichi.lang.util import to_numpy_type

from ..runtime import serial_copies


def _element_shape(f) -> tuple:
    """The trailing numpy dimensions of one element: () for a scalar field,
    (n,) for a vector field, (n, m) for a matrix field."""
    if isinstance(f, ScalarField):
        return ()
    return (f.n,) if f.ndim == 1 else (f.n, f.m)


class FieldBlock:
    """A fixed dict of fields (name -> ScalarField or MatrixField) copied to
    and from numpy as a whole. Fields of one element type share a flat
    buffer; each occupies size x components entries at its offset.
    serial: copy in one serial task or in a parallel loop per field
    (default: runtime.serial_copies, serial on a CPU only)."""

    def __init__(self, fields: dict, serial: bool | None = None):
        self.serial = serial_copies() if serial is None else bool(serial)
        self.names = list(fields)
        self.fields = dict(fields)
        self.layout = {}                   # name -> (dtype, offset, shape, element shape)
        groups = {}                        # numpy dtype -> [(field, offset, shape, element shape)]
        self.sizes = {}                    # numpy dtype -> total entries
        for k, f in self.fields.items():
            dt = np.dtype(to_numpy_type(f.dtype))
            shape, eshape = tuple(f.shape), _element_shape(f)
            off = self.sizes.get(dt, 0)
            self.layout[k] = (dt, off, shape, eshape)
            groups.setdefault(dt, []).append((f, off, shape, eshape))
            self.sizes[dt] = off + int(np.prod(shape + eshape, dtype=np.int64))
        self.groups = groups
        self._kernels = {}
        big = {str(dt): n for dt, n in self.sizes.items() if n >= 2 ** 31}
        if big:   # the kernels index the buffers in i32
            raise ValueError(f"FieldBlock: {big} entries of one type; at most 2**31 - 1 are allowed")

    # -------------------------------------------------------------- kernels
    def _kernel(self, dt, pull: bool):
        key = (dt, pull)
        if key not in self._kernels:
            self._kernels[key] = _make_copy_kernel(self.groups[dt], pull, self.serial)
        return self._kernels[key]

    # -------------------------------------------------------------- copies
    def to_numpy(self) -> dict[str, np.ndarray]:
        """Every field as a numpy array, as Field.to_numpy gives it."""
        bufs = {}
        for dt, size in self.sizes.items():
            bufs[dt] = np.empty(max(size, 1), dtype=dt)
            self._kernel(dt, True)(bufs[dt])
        out = {}
        for k in self.names:
            dt, off, shape, eshape = self.layout[k]
            count = int(np.prod(shape + eshape, dtype=np.int64))
            out[k] = bufs[dt][off:off + count].reshape(shape + eshape)
        return out

    def from_numpy(self, arrays: dict[str, np.ndarray]):
        """Write arrays[name] (the shape of to_numpy's array; cast to the
        field's type as Field.from_numpy does) into every field."""
        bufs = {dt: np.empty(max(size, 1), dtype=dt) for dt, size in self.sizes.items()}
        for k in self.names:
            dt, off, shape, eshape = self.layout[k]
            a = np.asarray(arrays[k])
            if a.shape != shape + eshape:
                raise ValueError(f"{k}: shape {a.shape}, the field has {shape + eshape}")
            bufs[dt][off:off + a.size] = a.reshape(-1)
        for dt, buf in bufs.items():
            self._kernel(dt, False)(buf)

    def zero(self):
        """Set every entry of every field to 0."""
        for dt, size in self.sizes.items():
            self._kernel(dt, False)(np.zeros(max(size, 1), dtype=dt))


def _make_copy_kernel(specs, pull: bool, serial: bool):
    """One kernel: for each (field, offset, shape, element shape) in specs, a
    loop copying the field into (pull) or out of a flat buffer, entry
    offset + (row-major index of the element) x components + component.
    serial: all the loops in one serial task (a CPU: one compiled function,
    3.3 against 4.3 s to compile a simulation's three, and a copy of tens
    of MB in milliseconds); else each loop parallel, as a GPU needs."""
    specs = [(f, off, shape, eshape, int(np.prod(eshape, dtype=np.int64)),
              tuple(int(np.prod(shape[d + 1:], dtype=np.int64)) for d in range(len(shape))))
             for f, off, shape, eshape in specs]
    chunks = [specs[c:c + 32] for c in range(0, len(specs), 32)]   # static loops of at most 32 (Taichi's unrolling warning)

    @ti.func
    def copy_all(buf: ti.template()):
        for c in ti.static(range(len(chunks))):
            for q in ti.static(range(len(chunks[c]))):
                f, off, shape, eshape, ncomp, strides = ti.static(chunks[c][q])
                if ti.static(len(shape) == 0):
                    _copy_element(f, ti.Vector([], ti.i32), buf, off, eshape, pull)
                else:
                    for I in ti.grouped(ti.ndrange(*shape)):
                        lin = 0
                        for d in ti.static(range(len(shape))):
                            lin += I[d] * strides[d]
                        _copy_element(f, I, buf, off + lin * ncomp, eshape, pull)

    if serial:
        @ti.kernel
        def copy(buf: ti.types.ndarray(ndim=1)):
            for _ in range(1):
                copy_all(buf)
    else:
        @ti.kernel
        def copy(buf: ti.types.ndarray(ndim=1)):
            copy_all(buf)
    return copy


@ti.func
def _copy_element(f: ti.template(), I, buf: ti.template(), base, eshape: ti.template(), pull: ti.template()):
    """One element of f (index I; an empty vector for a 0-D field) to or from
    buf[base:base + components]."""
    if ti.static(len(eshape) == 0):
        if ti.static(pull):
            buf[base] = f[I]
        else:
            f[I] = buf[base]
    elif ti.static(len(eshape) == 1):
        for a in ti.static(range(eshape[0])):
            if ti.static(pull):
                buf[base + a] = f[I][a]
            else:
                f[I][a] = buf[base + a]
    else:
        for a, b in ti.static(ti.ndrange(eshape[0], eshape[1])):
            if ti.static(pull):
                buf[base + a * eshape[1] + b] = f[I][a, b]
            else:
                f[I][a, b] = buf[base + a * eshape[1] + b]
