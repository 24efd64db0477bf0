"""Call CasADi functions on numpy arrays without conversion overhead.

Converting numpy arrays to ``casadi.DM`` costs about 100 ns per number, which
is 30 ms for the data of one 6100-step Riccati sweep. ``Function.buffer()``
lets CasADi read and write caller-owned memory instead. ``Buffered`` binds one
preallocated numpy buffer to every input and output of a function once, so a
call copies the arguments in and runs the compiled graph.

Long kernels (6100-step sweeps) are also compiled to C once: ``compiled``
generates the C code of a function with CasADi, builds it with the system C
compiler into a cache folder keyed by a hash of the code, and loads it back
as a CasADi ``external``. A sweep then runs about ten times faster than in
CasADi's virtual machine. Without a compiler, or with ``FLEXLINK_JIT=0``,
the virtual machine is used and the results are the same.

Layout: CasADi stores matrices column-major. A mapped input of CasADi shape
``(k, n)`` is therefore the numpy array ``(n, k)`` in C order, which is the
"rows are time" convention of this project. Kernel functions take their
matrix arguments as flat vectors in row-major order (see ``mat``), so a numpy
``(n, 4, 4)`` stack of matrices is passed as it is.
"""

import hashlib
import os
import pathlib
import shutil
import subprocess
import sys
import tempfile

import casadi as ca
import numpy as np

JIT_ENV = "FLEXLINK_JIT"  # set to 0 to evaluate every kernel in CasADi's virtual machine
CACHE_ENV = "FLEXLINK_JIT_CACHE"  # folder of compiled kernels (default: .jit_cache/ here)
CFLAGS = ("-O3", "-shared", "-fPIC")
JIT_MIN_STEPS = 500  # shorter sweeps run in the virtual machine: compiling would cost more
_warned = []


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
    fresh copy of every output, each as a flat float array. A caller on a hot
    path may instead write into ``input(name)``, call ``evaluate()`` and read
    ``output(name)``, without copies.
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

    def input(self, name):
        """The bound buffer of the input ``name`` (write into it)."""
        return self.inputs[self.fn.index_in(name)]

    def output(self, name):
        """The bound buffer of the output ``name`` (overwritten by each evaluation)."""
        return self.outputs[self.fn.index_out(name)]

    def evaluate(self):
        """Run the function on the bound buffers; returns CasADi's return code (0 = success)."""
        self._evaluate()
        return self._buffer.ret()

    def stats(self):
        """The statistics of the last evaluation (a solver's ``success``, ``return_status``, ...)."""
        return self._buffer.stats()

    def __call__(self, *args):
        if len(args) != len(self.inputs):
            raise ValueError(f"{self.fn.name()} takes {len(self.inputs)} inputs, got {len(args)}")
        for buf, a in zip(self.inputs, args):
            buf[:] = np.ravel(a)
        status = self.evaluate()
        if status != 0:
            raise RuntimeError(f"CasADi function {self.fn.name()} failed with return code {status}")
        return [out.copy() for out in self.outputs]


def _cache_dir():
    folder = os.environ.get(CACHE_ENV) or pathlib.Path(__file__).resolve().parent / ".jit_cache"
    folder = pathlib.Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    return folder


def _warn_once(message):
    if not _warned:
        _warned.append(message)
        print(f"fastcall: {message}; using CasADi's virtual machine", file=sys.stderr)


def compiled(fn):
    """``fn`` compiled to C and loaded as a CasADi ``external``, cached on disk.

    Falls back to ``fn`` itself (with one warning per process) when
    ``FLEXLINK_JIT=0``, when no C compiler is found, or when compiling fails.
    """
    if os.environ.get(JIT_ENV, "1") == "0":
        return fn
    cc = shutil.which(os.environ.get("CC", "cc")) or shutil.which("gcc")
    if cc is None:
        _warn_once("no C compiler found")
        return fn
    gen = ca.CodeGenerator(fn.name(), {"with_header": False})
    gen.add(fn)
    code = gen.dump()
    key = hashlib.sha256((code + " ".join(CFLAGS) + ca.__version__).encode()).hexdigest()[:20]
    try:
        folder = _cache_dir()
        library = folder / f"{fn.name()}_{key}.so"
        if not library.exists():
            source = folder / f"{fn.name()}_{key}.c"
            source.write_text(code)
            fd, tmp = tempfile.mkstemp(suffix=".so", dir=folder)
            os.close(fd)
            subprocess.run([cc, *CFLAGS, "-o", tmp, str(source)], check=True, capture_output=True)
            os.replace(tmp, library)  # atomic: a concurrent process never loads half a file
            source.unlink()
        return ca.external(fn.name(), str(library))
    except (OSError, subprocess.CalledProcessError, RuntimeError) as err:
        _warn_once(f"compiling {fn.name()} failed ({err})")
        return fn


def buffered_sweep(fn, n, accumulate=False):
    """``fn`` mapped (or, with ``accumulate``, ``mapaccum``-ed) over ``n`` samples.

    Compiled when ``n >= JIT_MIN_STEPS``, and bound to buffers.
    """
    swept = fn.mapaccum(n) if accumulate else fn.map(n)
    return Buffered(compiled(swept) if n >= JIT_MIN_STEPS else swept)
