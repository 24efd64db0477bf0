"""Named parts of a flat vector, declared once for CasADi and numpy alike.

A compiled kernel takes and returns flat vectors of doubles; a ``Layout`` names their parts and shapes
in order, so that neither the kernel nor its caller slices by computed offsets::

    LIN = Layout(A=(4, 4), B=(4,), c=(4,))     # 24 numbers: A row-major, then B, then c
    parts = LIN.split(ca.SX.sym("lin", LIN.size))   # {"A": 4 x 4 SX, "B": 4 x 1, "c": 4 x 1}
    LIN.view(lin)["A"]                          # numpy (..., 4, 4) view of lin (..., 24)

Matrices are row-major (``fastcall.mat``), so a numpy stack ``(n, 4, 4)`` is the flat rows it looks like.
"""

import math

import casadi as ca
import numpy as np

from flexlink.base.fastcall import flat, mat


class Layout:
    """The parts ``name=shape`` of a flat vector, in the order given (a shape is ``()``, ``(n,)`` or
    ``(rows, cols)``)."""

    def __init__(self, **parts):
        self.shapes = {name: tuple(shape) for name, shape in parts.items()}
        self.sizes = {name: math.prod(shape) for name, shape in self.shapes.items()}
        self.size = sum(self.sizes.values())
        ends = np.cumsum([0] + list(self.sizes.values()))
        self.slices = {name: slice(int(a), int(b)) for name, a, b in zip(self.shapes, ends[:-1], ends[1:])}

    def split(self, v):
        """The parts of the CasADi column ``v`` (``size`` rows) by name: matrices row-major, vectors as
        columns."""
        offsets = [s.start for s in self.slices.values()] + [self.size]
        parts = ca.vertsplit(v, offsets)
        return {name: mat(p, *shape) if len(shape) == 2 else p for (name, shape), p in zip(self.shapes.items(), parts)}

    def join(self, **parts):
        """The CasADi column of ``parts`` (every name of the layout), matrices flattened row-major."""
        return ca.vertcat(*[flat(parts[name]) if len(shape) == 2 else ca.vec(parts[name])
                            for name, shape in self.shapes.items()])

    def view(self, a):
        """Views of the numpy array ``a (..., size)`` by name, each ``(..., *shape)``."""
        lead = a.shape[:-1]  # splitting the last axis only: always a view, so writes reach ``a``
        return {name: a[..., s].reshape(lead + self.shapes[name]) for name, s in self.slices.items()}

    def pack(self, lead=(), **parts):
        """A new numpy array ``lead + (size,)`` holding ``parts`` (broadcast to ``lead``; missing ones zero)."""
        a = np.zeros(tuple(lead) + (self.size,))
        views = self.view(a)
        for name, value in parts.items():
            views[name][...] = value
        return a
