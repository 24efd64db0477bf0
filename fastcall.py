"""Call CasADi functions on numpy arrays without conversion overhead.

Converting numpy arrays to ``casadi.DM`` costs about 100 ns per number, which
is 30 ms for the data of one 6100-step Riccati sweep. ``Function.buffer()``
lets CasADi read and write caller-owned memory instead. ``Buffered`` binds one
preallocated numpy buffer to every input and output of a function once, so a
call copies the arguments in and runs the compiled graph.

Layout: CasADi stores matrices column-major. A mapped input of CasADi shape
``(k, n)`` is therefore the numpy array ``(n, k)`` in C order, which is the
"rows are time" convention of this project. Kernel functions take their
matrix arguments as flat vectors in row-major order (see ``mat``), so a numpy
``(n, 4, 4)`` stack of matrices is passed as it is.
"""

import casadi as ca
import numpy as np


def mat(v, rows, cols):
    """Read the flat CasADi vector ``v`` as a row-major ``(rows, cols)`` matrix."""
    return ca.reshape(v, cols, rows).T


def flat(M):
    """Flatten the CasADi matrix ``M`` in row-major order (inverse of ``mat``)."""
    return ca.vec(M.T)


class Buffered:
    """A CasADi ``Function`` bound to preallocated numpy buffers.

    Parameters
    ----------
    fn : casadi.Function
        Any function with dense inputs and outputs.

    Calling the object with one array-like per input (in the order and with
    the number of elements of the function's inputs) returns a list with a
    fresh copy of every output, each as a flat float array.
    """

    def __init__(self, fn):
        for i in range(fn.n_out()):
            if not fn.sparsity_out(i).is_dense():
                raise ValueError(f"output {fn.name_out(i)} of {fn.name()} must be dense")
        self.fn = fn
        self._buffer, self._evaluate = fn.buffer()
        self.inputs = [np.zeros(fn.nnz_in(i)) for i in range(fn.n_in())]
        self.outputs = [np.zeros(fn.nnz_out(i)) for i in range(fn.n_out())]
        for i, arr in enumerate(self.inputs):
            self._buffer.set_arg(i, memoryview(arr))
        for i, arr in enumerate(self.outputs):
            self._buffer.set_res(i, memoryview(arr))

    def __call__(self, *args):
        if len(args) != len(self.inputs):
            raise ValueError(f"{self.fn.name()} takes {len(self.inputs)} inputs, got {len(args)}")
        for buf, a in zip(self.inputs, args):
            buf[:] = np.ravel(a)
        self._evaluate()
        status = self._buffer.ret()
        if status != 0:
            raise RuntimeError(f"CasADi function {self.fn.name()} failed with return code {status}")
        return [out.copy() for out in self.outputs]
