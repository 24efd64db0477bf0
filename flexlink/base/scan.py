"""A stage function scanned over a window of any length, forward or backward, by compiled chunks.

A compiled ``mapaccum`` has its length built in, so a kernel of the window's length would be compiled for every
horizon (about a second each, and the explorer changes the horizon at a keystroke). A ``Scan`` instead covers
its ``H`` stages with the chunks of the binary decomposition of ``H`` (25 = 16 + 8 + 1), each a ``mapaccum``
kernel of a length in ``LENGTHS`` (longer windows repeat the longest). Every length of one stage function and
direction is compiled into one library, the first time that any is needed (``fastcall.compiled_set``), so no
horizon compiles anything after that. In CasADi's virtual machine (``FLEXLINK_JIT=0``, or the compiler's
fallback) one chunk covers the window: there is no length to compile.

Unlike ``fastcall.Sweep`` (which pads its last call and returns fresh arrays), a scan neither pads nor
copies: its buffers are flat numpy arrays of one row per stage, which the chunk kernels read and write through
views bound once, and which several scans can share (a backward pass's values are a forward pass's inputs,
``bind``). The stage arithmetic is the stage function's, whatever the chunks, so a scan equals a ``mapaccum``
of the whole window.
"""

import functools

import casadi as ca
import numpy as np

from flexlink.base.fastcall import Buffered, compiled_set, jit_enabled

LENGTHS = (1, 2, 4, 8, 16, 32, 64, 128, 256)  # the chunk kernels' lengths: powers of two, so any H is a sum


def pieces(horizon, lengths=LENGTHS):
    """The chunks ``[(start, length), ...]`` that cover ``horizon`` stages in order: the longest length as
    often as it fits, then the binary digits of the rest, longest first."""
    longest, out, start = lengths[-1], [], 0
    for _ in range(horizon // longest):
        out.append((start, longest))
        start += longest
    for length in reversed(lengths[:-1]):
        if (horizon - start) >= length:
            out.append((start, length))
            start += length
    if start != horizon:
        raise ValueError(f"lengths {lengths} cannot cover {horizon} stages")
    return out


@functools.lru_cache(maxsize=16)
def _exchange(length):
    return ca.DM(ca.Sparsity.triplet(length, length, list(range(length)), list(range(length - 1, -1, -1))), 1.0)


def reversed_columns(M):
    """The columns of the CasADi matrix ``M`` (stages) in reverse order, for a backward sweep: a product with
    the exchange matrix (exact), whose code is one loop, where indexing would write every index into it."""
    return M @ _exchange(M.shape[1])


def chunk_function(fn, length, backward):
    """``fn`` (``(carry, *stage inputs) -> (carry_next, *stage outputs)``) over ``length`` stages: inputs the
    carry before the chunk and one ``(width, length)`` matrix per stage input, outputs the carry after each
    stage and the stage outputs, all in stage order. ``backward``: the stages run from the last to the first
    (column ``k`` of the carries is the carry after stage ``k``, the input of stage ``k - 1``)."""
    carry = ca.MX.sym(fn.name_in(0), fn.size_in(0))
    stages = [ca.MX.sym(fn.name_in(i), fn.nnz_in(i), length) for i in range(1, fn.n_in())]
    if not backward:
        outputs = fn.mapaccum(length)(carry, *stages)
    else:
        outputs = [reversed_columns(M) for M in fn.mapaccum(length)(carry, *(reversed_columns(S) for S in stages))]
    direction = "backward" if backward else "forward"
    return ca.Function(f"{fn.name()}_{direction}_{length}", [carry, *stages], outputs,
                       [fn.name_in(i) for i in range(fn.n_in())], [fn.name_out(j) for j in range(fn.n_out())])


def chunk_kernels(fn, horizon, backward, lengths=LENGTHS):
    """``{length: kernel}`` for a scan of ``fn`` over ``horizon`` stages: every one of ``lengths`` compiled
    together (one library for every horizon), or the virtual machine's one whole-window function."""
    if jit_enabled():
        try:
            return _compiled_chunks(fn, backward, tuple(lengths))
        except _NotCompiled:  # the fallback's warning is printed; not cached, so that a later scan tries again
            pass
    return {horizon: _vm_chunk(fn, horizon, backward)}


class _NotCompiled(Exception):
    pass


@functools.lru_cache(maxsize=16)  # by the stage function itself (its owner caches it): loaded once a process
def _compiled_chunks(fn, backward, lengths):
    functions = [chunk_function(fn, length, backward) for length in lengths]
    kernels = compiled_set(f"{fn.name()}_{'backward' if backward else 'forward'}_scan", functions)
    if kernels is None:
        raise _NotCompiled  # an exception is not kept by lru_cache
    return dict(zip(lengths, kernels))


@functools.lru_cache(maxsize=32)  # bounded: the explorer may try many horizons
def _vm_chunk(fn, horizon, backward):
    return chunk_function(fn, horizon, backward)


class Scan:
    """``fn`` scanned over ``horizon`` stages on flat buffers of one row per stage (module docstring).

    ``fn(carry, *stage_inputs) -> (carry_next, *stage_outputs)``. Forward, the carry ``x_0`` (``initial``)
    gives ``carry`` rows ``x_0 .. x_H``; ``backward``, the stages run from the last and ``initial`` is row
    ``H``: row ``t`` is then the carry that stage ``t`` returns. ``input(name)`` and ``output(name)`` are the
    flat ``(H, width)`` buffers of the stage inputs and outputs; ``bind`` lets an input read another array.
    ``lengths``: the chunk lengths, which must cover ``horizon`` (``(horizon,)``: one kernel of the whole
    window, compiled for that horizon, what ``benchmarks.bench_scan`` compares with).
    """

    def __init__(self, fn, horizon, backward=False, lengths=LENGTHS):
        if horizon < 1:
            raise ValueError(f"a scan needs at least one stage, got {horizon}")
        columns = [fn.sparsity_in(i) for i in range(fn.n_in())] + [fn.sparsity_out(j) for j in range(fn.n_out())]
        if not all(sp.is_dense() and sp.size2() == 1 for sp in columns):
            raise ValueError(f"the inputs and outputs of {fn.name()} must be dense column vectors for a scan")
        self.fn, self.horizon, self.backward = fn, horizon, backward
        kernels = chunk_kernels(fn, horizon, backward, lengths)
        chunks = pieces(horizon, tuple(sorted(kernels)))
        self._chunks = [(a, c, Buffered(kernels[c])) for a, c in (reversed(chunks) if backward else chunks)]
        self._runs = [kernel.run for _, _, kernel in self._chunks]
        self._width = {fn.name_in(i): fn.nnz_in(i) for i in range(fn.n_in())}
        self._width.update({fn.name_out(j): fn.nnz_out(j) for j in range(fn.n_out())})
        self._carry_in, self._carry_out = fn.name_in(0), fn.name_out(0)
        nc = self._width[self._carry_in]
        self.carry = np.zeros((horizon + 1) * nc)
        edge = horizon if backward else 0
        self._edge = self.carry[edge * nc:(edge + 1) * nc]
        self.initial = np.zeros(nc)
        self._inputs, self._outputs = {}, {}
        for a, c, kernel in self._chunks:
            first = a + c if backward else a  # the carry row this chunk starts from
            kernel.bind_input(self._carry_in, self.carry[first * nc:(first + 1) * nc])
            rows = slice(a * nc, (a + c) * nc) if backward else slice((a + 1) * nc, (a + c + 1) * nc)
            kernel.bind_output(self._carry_out, self.carry[rows])
        for i in range(1, fn.n_in()):
            self.bind(fn.name_in(i), np.zeros(horizon * fn.nnz_in(i)))
        for j in range(1, fn.n_out()):
            name, width = fn.name_out(j), fn.nnz_out(j)
            self._outputs[name] = np.zeros(horizon * width)
            for a, c, kernel in self._chunks:
                kernel.bind_output(name, self._outputs[name][a * width:(a + c) * width])

    def input(self, name):
        """The flat buffer of the stage input ``name`` (stage ``t`` is row ``t``, or row ``t + offset`` of a
        bound array)."""
        return self._inputs[name]

    def output(self, name):
        """The flat buffer of the stage output ``name`` (overwritten by each evaluation)."""
        return self._outputs[name]

    def bind(self, name, array, offset=0):
        """Let the stage input ``name`` read stage ``t`` from row ``t + offset`` of the flat, C-contiguous
        float64 ``array`` (another scan's buffer, say); returns it."""
        width = self._width[name]
        if array.dtype != np.float64 or array.ndim != 1 or not array.flags.c_contiguous \
                or array.size < (self.horizon + offset) * width:
            raise ValueError(f"input {name} of the scan of {self.fn.name()} needs a flat C-contiguous float64 "
                             f"array of at least {(self.horizon + offset) * width} numbers, got {array.dtype} "
                             f"{array.shape}")
        for a, c, kernel in self._chunks:
            kernel.bind_input(name, array[(a + offset) * width:(a + offset + c) * width])
        self._inputs[name] = array
        return array

    def bind_initial(self, array):
        """Let the scan start from ``array`` (copied into its carry at each evaluation); returns it."""
        if array.shape != self.initial.shape or array.dtype != np.float64 or not array.flags.c_contiguous:
            raise ValueError(f"the initial carry of the scan of {self.fn.name()} is {self.initial.size} contiguous "
                             f"float64 numbers, got {array.dtype} {array.shape}")
        self.initial = array
        return array

    def evaluate(self):
        """Run the chunks in order on the bound buffers. The return codes are not asked for (0.5 us a chunk,
        against 0.1 to 2 us for the chunk itself): ``status`` gives them; a caller checks its results anyway
        (the box-constrained LQR by its natural residual)."""
        self._edge[:] = self.initial
        for run in self._runs:
            run()

    def status(self):
        """0, or the first nonzero CasADi return code of the last evaluation's chunks."""
        return next((code for code in (kernel.stats_code() for _, _, kernel in self._chunks) if code), 0)
