"""Call CasADi functions on numpy arrays without conversion overhead.

Converting numpy arrays to ``casadi.DM`` costs about 100 ns per number, which
is 30 ms for the data of one 6100-step Riccati sweep. ``Function.buffer()``
lets CasADi read and write caller-owned memory instead. ``Buffered`` binds one
preallocated numpy buffer to every input and output of a function once, so a
call copies the arguments in and runs the compiled graph.

A ``Sweep`` applies one stage function along a trajectory or a batch of any
length: it calls a ``map``/``mapaccum`` kernel of a fixed length (``CHUNKS``)
as often as needed, reading and writing the caller's arrays in place where it
can. The kernels are compiled to C once: ``compiled`` generates the C code of
a function with CasADi, builds it with the system C compiler into a cache
folder and loads it back as a CasADi ``external``. A sweep then runs about ten
times faster than in CasADi's virtual machine. Whenever compiling is off or
impossible, the virtual machine is used and the results are the same.

The compiled libraries live in the compile cache (``compile_cache``: its location, its key, its size
limit, its safety with concurrent processes and corrupt files). ``FLEXLINK_JIT=0`` switches compiling
off (read at each call, so that a test can run the same sweeps both ways).

Layout: CasADi stores matrices column-major. A mapped input of CasADi shape
``(k, n)`` is therefore the numpy array ``(n, k)`` in C order, which is the
"rows are time" convention of this project. Kernel functions take their
matrix arguments as flat vectors in row-major order (see ``mat``), so a numpy
``(n, 4, 4)`` stack of matrices is passed as it is.
"""

import ctypes
import functools
import os

import casadi as ca
import numpy as np

from flexlink.base import compile_cache
from flexlink.base.compile_cache import CACHE_ENV, cache_folder  # noqa: F401 - the cache's folder, as before

JIT_ENV = "FLEXLINK_JIT"  # set to 0 to evaluate every kernel in CasADi's virtual machine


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

    def bind_input(self, name, array):
        """Let the input ``name`` read ``array`` from now on instead of its own buffer (no copy): another
        function's output buffer, say, so that one function feeds the next. ``array`` is a C-contiguous
        float64 array of the input's size, kept alive here; returns it."""
        i = self.fn.index_in(name)
        if array.dtype != np.float64 or not array.flags.c_contiguous or array.size != self.inputs[i].size:
            raise ValueError(f"input {name} of {self.fn.name()} needs a C-contiguous float64 array of "
                             f"{self.inputs[i].size} numbers, got {array.dtype} {array.shape}")
        self._buffer.set_arg(i, memoryview(array).cast("B"))
        self.inputs[i] = array
        return array

    def bind_output(self, name, array):
        """Let the output ``name`` be written into ``array`` (C-contiguous float64 of its size, kept alive
        here) instead of its own buffer; returns it."""
        j = self.fn.index_out(name)
        if array.dtype != np.float64 or not array.flags.c_contiguous or array.size != self.outputs[j].size:
            raise ValueError(f"output {name} of {self.fn.name()} needs a C-contiguous float64 array of "
                             f"{self.outputs[j].size} numbers, got {array.dtype} {array.shape}")
        self._buffer.set_res(j, memoryview(array).cast("B"))
        self.outputs[j] = array
        return array

    def evaluate(self):
        """Run the function on the bound buffers; returns CasADi's return code (0 = success)."""
        self._evaluate()
        return self._buffer.ret()

    @property
    def run(self):
        """The bare call of ``evaluate``, which does not ask for the return code (``stats_code`` does)."""
        return self._evaluate

    def stats_code(self):
        """CasADi's return code of the last evaluation (0 = success)."""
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


def _evaluates(ext, fn):
    """Whether the loaded ``ext`` has the signature of ``fn`` and runs (on zeros)."""
    if (ext.n_in(), ext.n_out()) != (fn.n_in(), fn.n_out()):
        return False
    if any(ext.sparsity_in(i) != fn.sparsity_in(i) for i in range(fn.n_in())):
        return False
    if any(ext.sparsity_out(i) != fn.sparsity_out(i) for i in range(fn.n_out())):
        return False
    try:
        ext.call([ca.DM(ext.sparsity_in(i), 0) for i in range(ext.n_in())])
    except RuntimeError:
        return False
    return True


def _load(fn, library):
    """The external of ``fn`` in ``library``, or None if it is absent or broken."""
    # Checked first: a truncated library can kill the process (SIGBUS) in dlopen.
    if not compile_cache.is_sealed(library):
        return None
    try:
        ext = ca.external(fn.name(), str(library))
    except RuntimeError:
        return None
    return ext if _evaluates(ext, fn) else None


def jit_enabled():
    """Whether kernels are compiled (``FLEXLINK_JIT`` is not ``0``), read now."""
    return os.environ.get(JIT_ENV, "1") != "0"


def compiled(fn):
    """``fn`` compiled to C and loaded as a CasADi ``external``, cached on disk.

    Falls back to ``fn`` itself, with one warning line per process, when
    ``FLEXLINK_JIT=0`` (no warning then), when no C compiler is found, when
    compiling fails or when the cache folder cannot be written. The cache is
    ``compile_cache``'s.
    """
    loaded = compiled_set(fn.name(), [fn])
    return fn if loaded is None else loaded[0]


def compiled_set(name, functions):
    """``functions`` compiled into one library named ``name`` (one compiler run for all of them), each loaded
    as a CasADi ``external``: a tuple in their order. None where ``compiled`` falls back to the virtual machine
    (with its one warning line; silently for ``FLEXLINK_JIT=0``): the caller has a path without it."""
    if not jit_enabled():
        return None
    try:
        try:
            code = c_code(name, functions)
        except RuntimeError as err:
            raise compile_cache.Fallback(f"CasADi cannot generate C code for {name} "
                                         f"({compile_cache.short_line(str(err))})") from None
        return compile_cache.cached(name, code, lambda library: _load_all(functions, library))
    except compile_cache.Fallback as reason:
        compile_cache.print_once("warning", f"{reason}; using CasADi's virtual machine")
        return None


def _load_all(functions, library):
    loaded = tuple(_load(fn, library) for fn in functions)
    return None if any(ext is None for ext in loaded) else loaded


def c_code(name, functions):
    """The C code of CasADi ``functions`` in one file (each callable by its name), for ``library``."""
    gen = ca.CodeGenerator(name, {"with_header": False})
    for fn in functions:
        gen.add(fn)
    return gen.dump()


def _load_library(library, check):
    """``ctypes.CDLL`` of ``library`` when it is sealed, loads and passes ``check(lib)``; else None."""
    if not compile_cache.is_sealed(library):
        return None
    try:
        lib = ctypes.CDLL(str(library))
    except OSError:
        return None
    return lib if check(lib) else None


def library(name, code, check=lambda lib: True):
    """The C ``code`` compiled into the cache of kernels and loaded with ``ctypes``, or None.

    For C loops written around CasADi's generated stage functions (``c_code``), called on numpy
    buffers by address. The cache, its key (the code, the compiler, ``CFLAGS``, CasADi's version), its
    seal and its messages are those of ``compiled``; ``check(lib)`` is the first evaluation (a library
    that fails it is rebuilt once). None, with the same one warning line, wherever ``compiled`` would fall
    back to the virtual machine (silently for ``FLEXLINK_JIT=0``): the caller has a path without it.
    """
    if not jit_enabled():
        return None
    try:
        return compile_cache.cached(name, code, lambda path: _load_library(path, check))
    except compile_cache.Fallback as reason:
        compile_cache.print_once("warning", f"{reason}; using CasADi's virtual machine")
        return None


# --------------------------------------------------------------------------
# Sweeps of any length with one compiled kernel per function.
# --------------------------------------------------------------------------

CHUNKS = (64, 256, 1024)  # steps per call of a compiled sweep kernel; a sweep uses the smallest that fits


@functools.lru_cache(maxsize=None)
def _chunk_kernel(fn, length, accumulate):
    """``fn`` mapped (or ``mapaccum``-ed) over ``length`` steps, compiled; and whether it is compiled."""
    swept = fn.mapaccum(length) if accumulate else fn.map(length)
    kernel = compiled(swept)
    return kernel, kernel is not swept


class _Bound(Buffered):
    """A kernel of ``length`` stages with its own padded scratch buffers; its arguments can be rebound to
    other memory for one evaluation (zero-copy, through ``buffer``) and back. ``evaluate`` raises on failure."""

    def __init__(self, kernel, length):
        super().__init__(kernel)
        self.length = length
        self.buffer = self._buffer

    def evaluate(self):
        status = super().evaluate()
        if status != 0:
            raise RuntimeError(f"CasADi function {self.fn.name()} failed with return code {status}")
        return status


class Sweep:
    """A CasADi stage function applied along a sequence of any length.

    Parameters
    ----------
    fn : casadi.Function
        One stage. With ``accumulate``, ``fn(carry, *stage_inputs) ->
        (carry_next, *stage_outputs)`` and the carry passes from stage to
        stage (``mapaccum``); otherwise ``fn(*stage_inputs) -> stage_outputs``
        (``map``).
    accumulate : bool
    constant : tuple of int
        Indices (into ``fn``'s inputs) of inputs that are the same at every
        stage; give them once with ``set_constant`` instead of with each call.
    chunks : tuple of int
        The kernel lengths it may use (default ``CHUNKS``); a sweep whose
        stages are costly and whose lengths are short (a batch of closed
        loops) wastes less on padding with a short one.

    Calling the sweep with the carry (if any) and one array per non-constant
    stage input, each with one row per stage (``(n, k)``, or ``(n,)`` when
    ``k = 1``), returns one array ``(n, k)`` per output (for ``accumulate``
    the first is the carry after each stage). The returned arrays are fresh.

    Why chunks: a compiled ``map`` has its length built in, and compiling
    costs about a second. A sweep instead calls a kernel of a fixed length
    (the smallest of ``CHUNKS`` that holds ``n``, else the largest) as often
    as needed, passing the carry from call to call and padding the last call
    (the padded stages' outputs are dropped), so each function is compiled
    once for all lengths. Without a compiler the virtual machine sweeps
    exactly ``n`` stages in one call. The buffers belong to this object.
    """

    def __init__(self, fn, accumulate=False, constant=(), chunks=CHUNKS):
        self.fn, self.accumulate, self.chunks = fn, accumulate, tuple(chunks)
        self.constant = tuple(constant)
        first = 1 if accumulate else 0
        if any(i < first or i >= fn.n_in() for i in self.constant):
            raise ValueError(f"constant inputs of {fn.name()} must be stage inputs, got {self.constant}")
        self._mapped = [i for i in range(first, fn.n_in()) if i not in self.constant]
        self._widths_in = [fn.nnz_in(i) for i in self._mapped]
        self._n_out = fn.n_out()
        self._widths_out = [fn.nnz_out(j) for j in range(self._n_out)]
        self._values = {}
        self._kernels = {}  # (length, compiled) -> Buffered
        self._lengths = {}  # (n, jit) -> (kernel length, compiled), asked of CasADi once: a sweep may run
        # once per time step
        # one row of a map without constants: the stage function itself (3 us instead of 9 us a call)
        self._single = None if accumulate or self.constant else Buffered(fn)

    def set_constant(self, index, value):
        """Set the constant stage input ``index`` (written into every stage of the buffers)."""
        if index not in self.constant:
            raise ValueError(f"input {index} of {self.fn.name()} is not a constant input")
        value = np.asarray(value, dtype=float).ravel()
        if value.size != self.fn.nnz_in(index):
            raise ValueError(f"input {index} of {self.fn.name()} takes {self.fn.nnz_in(index)} numbers, "
                             f"got {value.size}")
        self._values[index] = value
        for (length, _), kernel in self._kernels.items():
            kernel.inputs[index].reshape(length, -1)[:] = value

    def _length(self, n):
        """``(kernel length, compiled)`` of a sweep of ``n`` stages."""
        key = (n, jit_enabled())
        if key not in self._lengths:
            fits = [c for c in self.chunks if c >= n]
            length = fits[0] if fits else self.chunks[-1]
            is_compiled = key[1] and _chunk_kernel(self.fn, length, self.accumulate)[1]
            # the virtual machine has no compile cost, so no padding either: exactly n stages
            self._lengths[key] = (length, True) if is_compiled else (n, False)
        return self._lengths[key]

    def _kernel(self, length, is_compiled):
        if (length, is_compiled) not in self._kernels:
            if is_compiled:
                kernel = _chunk_kernel(self.fn, length, self.accumulate)[0]
            else:  # the virtual machine, exactly n stages
                kernel = self.fn.mapaccum(length) if self.accumulate else self.fn.map(length)
            bound = _Bound(kernel, length)
            for index, value in self._values.items():
                bound.inputs[index].reshape(length, -1)[:] = value
            self._kernels[length, is_compiled] = bound
        return self._kernels[length, is_compiled]

    def prepare(self, n):
        """Build (compile, or load) and bind the kernel that sweeps of ``n`` stages use, now."""
        self._kernel(*self._length(n))
        return self

    def __call__(self, *args, carries=True, out=None):
        """Sweep ``n`` stages; returns one ``(n, k)`` array per output.

        With ``carries=False`` the first output is only the final carry ``(k,)``. ``out`` gives arrays to
        write the (stage) outputs into, ``(>= n, k)`` each, instead of new ones. Full chunks of C-contiguous
        float arrays are read and written in place (no copy); the rest goes through the kernel's buffers.
        """
        if self._single is not None and out is None and len(args) == len(self._mapped) and len(args[0]) == 1:
            return [o[None, :] for o in self._single(*args)]  # one row of a plain map: the stage function
        carry, stage = (args[0], args[1:]) if self.accumulate else (None, args)
        if len(stage) != len(self._mapped):
            raise ValueError(f"{self.fn.name()} sweep takes {len(self._mapped)} stage inputs, got {len(stage)}")
        missing = [i for i in self.constant if i not in self._values]
        if missing:
            raise ValueError(f"constant inputs {missing} of {self.fn.name()} are not set")
        n = len(stage[0])
        length, is_compiled = self._length(n)
        kernel = self._kernel(length, is_compiled)
        widths_in = self._widths_in
        stage = [_rows(a, n, k) for a, k in zip(stage, widths_in)]
        keep_all = carries or not self.accumulate
        first_out = 0 if keep_all else 1
        n_out = self._n_out
        if out is None:
            out = [np.empty((n, k)) for k in self._widths_out[first_out:]]
        results = [o[:n] for o in out]
        carry_rows = kernel.outputs[0].reshape(length, -1)
        if self.accumulate:
            kernel.inputs[0][:] = np.ravel(carry)
        buffer = kernel.buffer
        for start in range(0, n, length):
            m = min(length, n - start)
            bound = []
            for i, a, k in zip(self._mapped, stage, widths_in):
                if m == length and a.flags.c_contiguous:
                    buffer.set_arg(i, memoryview(a[start : start + m]).cast("B"))
                    bound.append(("in", i))
                else:
                    kernel.inputs[i].reshape(length, k)[:m] = a[start : start + m]
            direct_out = []
            for j, o in zip(range(first_out, n_out), out):
                if m == length and o.flags.c_contiguous and o.shape[0] >= start + m:
                    buffer.set_res(j, memoryview(o[start : start + m]).cast("B"))
                    direct_out.append(j)
            try:
                kernel.evaluate()
            finally:  # back to the kernel's own buffers: the caller's arrays must not stay bound
                for _, i in bound:
                    buffer.set_arg(i, memoryview(kernel.inputs[i]))
                for j in direct_out:
                    buffer.set_res(j, memoryview(kernel.outputs[j]))
            for j, o in zip(range(first_out, n_out), out):
                if j not in direct_out:
                    o[start : start + m] = kernel.outputs[j].reshape(length, -1)[:m]
            if self.accumulate:
                last = results[0][start + m - 1] if keep_all else carry_rows[m - 1]
                kernel.inputs[0][:] = last
        if self.accumulate and not carries:
            return [kernel.inputs[0].copy()] + results
        return results


def _rows(a, n, k):
    """``a`` as ``(n, k)`` float rows (a view when it can be one)."""
    a = np.asarray(a, dtype=float)
    if a.ndim == 2 and a.shape == (n, k):
        return a
    return a.reshape(n, k)
