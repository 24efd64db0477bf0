"""The sweeps of Newton's method (``newton``): one stage of each as a CasADi function, and two ways to run
them along a trajectory.

The stages (their formulas are in ``newton``'s docstring):

- backward: the Jacobians, the cost gradients, one step of the affine LQR's Riccati recursion, the
  closed-loop costate and the stage's term of the slope ``dJ`` (the exact Hessian also carries the
  Gauss-Newton recursion, whose costate weights the second-order term);
- update: one step of the closed-loop update on the model, with the stage's cost and its accurate
  difference; the first rollout of a line search also propagates the direction's linearized closed loop.

Two runners with one interface (``backward``, ``rollout``), which agree to 1e-12 relative
(``tests/solvers/test_newton_kernels.py``; both sum the stages' terms with numpy):

- ``Fused`` (the default): one C function per sweep, written around CasADi's generated code of the
  stages and compiled once into the kernel cache (``fastcall.library``). It walks the trajectory
  forward or backward through pointers into the caller's arrays (no reversed copies, no chunks) and
  writes every output in place. The backward sweep keeps the Jacobians it computes, so the first
  rollout propagates the direction without computing them again. It halves a Task 2 solve against
  ``Chunked`` (``python -m benchmarks.bench_layers``), which alone would miss the 15 ms target.
- ``Chunked`` (the reference, and the path without a compiler): ``fastcall.Sweep`` of the same stages
  (CasADi's ``mapaccum``, compiled in chunks or in the virtual machine), with numpy around it.
"""

import ctypes
import functools

import casadi as ca
import numpy as np

from dynamics import NU, NX
from flexlink.base import fastcall
from flexlink.base.fastcall import CHUNKS, Sweep, mat
from flexlink.base.layout import Layout
from ltv_solver_LQR import riccati_stage

_UPPER = [(i, j) for i in range(NX) for j in range(i, NX)]  # the 10 entries of a symmetric 4 x 4 matrix
NP = len(_UPPER)
# What a sweep carries from stage to stage (CasADi's mapaccum takes it as one vector): its fields in order.
RECURSION = Layout(P=(NP,), p=(NX,), lam=(NX,))  # one Riccati recursion: P (upper triangle), p, the costate
EXACT = Layout(**RECURSION.shapes, **{f"{name}_exact": shape for name, shape in RECURSION.shapes.items()})  # both
DIRECTION = Layout(xn=(NX,), dx=(NX,))  # the first rollout: the new state and the direction's state


def _symmetric(v):
    """The symmetric ``(4, 4)`` SX matrix of its upper triangle ``v (10,)`` (row by row)."""
    M = ca.SX(NX, NX)
    for k, (i, j) in enumerate(_UPPER):
        M[i, j] = v[k]
        M[j, i] = v[k]
    return M


def _upper(M):
    return ca.vertcat(*[M[i, j] for i, j in _UPPER])


def upper_triangle(P):
    """The upper triangle ``(10,)`` of a symmetric numpy ``(4, 4)``, as the kernels carry it."""
    return np.array([P[i, j] for i, j in _UPPER])


def end_carry(QT, qT, exact, out=None):
    """The backward sweep's carry at the last sample: ``P = QT``, ``p = lambda = qT`` (for both recursions with
    the exact Hessian), written into ``out`` when given."""
    layout = EXACT if exact else RECURSION
    out = np.empty(layout.size) if out is None else out
    fields = layout.view(out)
    for suffix in ("", "_exact") if exact else ("",):
        fields["P" + suffix][:] = upper_triangle(QT)
        fields["p" + suffix][:] = qT
        fields["lam" + suffix][:] = qT
    return out


def _riccati(A, B, Wxx, Wuu, Wux, q, r, P, p, lam):
    """One backward step of the affine LQR (``ltv_solver_LQR.riccati_stage``, no drift), and the
    closed-loop costate.

    Returns ``K, sigma, Huu, P_t, p_t``, the costate ``lambda_t = q + K' r + (A + B K)' lambda_{t+1}``
    and this stage's term ``(r + B' lambda_{t+1}) sigma`` of the slope ``dJ`` along the closed-loop update.
    ``P_t`` is symmetric; only its upper triangle is carried.
    """
    K, sigma, Huu, P_new, p_new = riccati_stage(P, p, A, B, Wxx, Wuu, Wux, q, r, ca.SX(NX, 1))
    lam_new = q + K.T @ r + (A + B @ K).T @ lam
    slope = (r + B.T @ lam) * sigma
    return K, sigma, Huu, P_new, p_new, lam_new, slope


def _backward_stage(model, exact):
    """The symbols and expressions of backward stage ``t``: the carried ``(P, p, lambda)`` at ``t+1`` to
    ``t`` (with the exact Hessian, the Gauss-Newton triple, whose costate weights the second-order term,
    and the exact one: ``EXACT``); ``K (1, 4), sigma, Huu`` and the stage's term of ``dJ``; the Jacobians.
    Returns ``(inputs, carry_t, [K, sigma, Huu, slope], [A (row-major), B])``; the weights ``Q`` (row-major)
    and ``R`` are inputs."""
    x, u, xr, ur = ca.SX.sym("x", NX), ca.SX.sym("u"), ca.SX.sym("xr", NX), ca.SX.sym("ur")
    Q_flat, R, alpha = ca.SX.sym("Q", NX * NX), ca.SX.sym("R"), ca.SX.sym("alpha")
    A_flat, B = model.jac(x, u)
    A, Q = mat(A_flat, NX, NX), mat(Q_flat, NX, NX)
    q, r = Q @ (x - xr), R * (u - ur)
    carry = ca.SX.sym("carry", (EXACT if exact else RECURSION).size)
    c = (EXACT if exact else RECURSION).split(carry)
    K, sigma, Huu, P_new, p_new, lam_new, slope = _riccati(A, B, Q, R, ca.SX.zeros(1, NX), q, r,
                                                           _symmetric(c["P"]), c["p"], c["lam"])
    carry_new = [_upper(P_new), p_new, lam_new]
    if exact:
        H = mat(model.hess(x, u, c["lam"]), NX + NU, NX + NU)  # the Gauss-Newton closed-loop costate
        K, sigma, Huu, Pe_new, pe_new, lame_new, slope = _riccati(
            A, B, Q + alpha * H[:NX, :NX], R + alpha * H[NX, NX], alpha * H[NX:, :NX], q, r,
            _symmetric(c["P_exact"]), c["p_exact"], c["lam_exact"])
        carry_new += [_upper(Pe_new), pe_new, lame_new]
    inputs = [carry, x, u, xr, ur, Q_flat, R] + ([alpha] if exact else [])
    return inputs, ca.vertcat(*carry_new), [ca.vec(K.T), sigma, Huu, slope], [A_flat, B]


BACKWARD_IN = ("carry", "x", "u", "xr", "ur", "Q", "R", "alpha")
BACKWARD_OUT = ("carry_next", "K", "sigma", "Huu", "slope")


def backward_kernel(model, exact):
    """Backward stage ``(carry, x, u, xr, ur, Q, R[, alpha]) -> (carry_t, K (4), sigma, Huu, dJ term)``."""
    inputs, carry_new, stage, _ = _backward_stage(model, exact)
    return ca.Function("newton_backward" + ("_exact" if exact else ""), inputs, [carry_new, *stage],
                       BACKWARD_IN[: len(inputs)], BACKWARD_OUT)


def _update_stage(model, with_direction, jacobians):
    """Forward stage of the closed-loop update ``u_t = u_t + gamma sigma_t + K_t (x_new_t - x_t)``: the
    new state and input, the stage's cost and its accurate difference ``1/2 (a - b)' W (a + b - 2 ref)``.

    Returns the symbols ``(carry [xn[, dx]], stage inputs [x, u, K, sigma, xr, ur, Q, R, gamma[, A, B]])``
    and the expressions ``(carry [xn+[, dx+]], outputs [un, cost, diff[, du]])``. ``with_direction`` also
    propagates the linearized closed loop of the direction, ``du = sigma + K dx``, ``dx+ = A dx + B du``,
    with the Jacobians at ``x_t, u_t``: the inputs ``A`` (row-major) and ``B`` when ``jacobians`` is given
    (kept by the backward sweep), else computed here.
    """
    xn, x, u, xr, ur = ca.SX.sym("xn", NX), ca.SX.sym("x", NX), ca.SX.sym("u"), ca.SX.sym("xr", NX), ca.SX.sym("ur")
    K, sigma, Q_flat, R = ca.SX.sym("K", NX), ca.SX.sym("sigma"), ca.SX.sym("Q", NX * NX), ca.SX.sym("R")
    gamma = ca.SX.sym("gamma")
    Q = mat(Q_flat, NX, NX)
    un = u + gamma * sigma + ca.dot(K, xn - x)
    diff = 0.5 * ca.dot(xn - x, Q @ (xn + x - 2 * xr)) + 0.5 * R * (un - u) * (un + u - 2 * ur)
    stage = 0.5 * ca.dot(xn - xr, Q @ (xn - xr)) + 0.5 * R * (un - ur) ** 2
    carry_in, carry_out, outs = [xn], [model.step(xn, un)], [un, stage, diff]
    stage_in = [x, u, K, sigma, xr, ur, Q_flat, R, gamma]
    if with_direction:
        dx = ca.SX.sym("dx", NX)
        if jacobians:
            A_flat, B = ca.SX.sym("A", NX * NX), ca.SX.sym("B", NX)
            stage_in += [A_flat, B]
        else:
            A_flat, B = model.jac(x, u)
        du = sigma + ca.dot(K, dx)
        carry_in.append(dx)
        carry_out.append(mat(A_flat, NX, NX) @ dx + B * du)
        outs.append(du)
    return carry_in, stage_in, carry_out, outs


UPDATE_IN = ("carry", "x", "u", "K", "sigma", "xr", "ur", "Q", "R", "gamma")
UPDATE_OUT = ("carry_next", "un", "cost", "diff", "du")


def update_kernel(model, with_direction):
    """Forward stage ``(carry, x, u, K, sigma, xr, ur, Q, R, gamma) -> (carry+, un, cost, diff[, du])``, the
    carry being ``xn`` (and ``dx`` with the direction: ``DIRECTION``)."""
    carry_in, stage_in, carry_out, outs = _update_stage(model, with_direction, False)
    fn = ca.Function("stage", carry_in + stage_in, [ca.vertcat(*carry_out), *outs])
    c = ca.SX.sym("carry", NX * len(carry_in))
    args = list(DIRECTION.split(c).values()) if with_direction else [c]
    name = "newton_update" + ("_direction" if with_direction else "")
    return ca.Function(name, [c] + stage_in, fn(*args, *stage_in), UPDATE_IN, UPDATE_OUT[: 1 + len(outs)])


@functools.lru_cache(maxsize=32)
def kernels(model, hessian):
    """The stage functions of the chunked sweeps of a model (size-independent, see ``fastcall.Sweep``)."""
    return dict(backward=backward_kernel(model, hessian == "exact"), update=update_kernel(model, False),
                first=update_kernel(model, True))


def rows(n):
    """Rows of an output buffer of ``n`` stages: whole chunks of the chunked sweeps."""
    return -(-n // CHUNKS[-1]) * CHUNKS[-1]


def _constants(fn):
    """The indices of the inputs of the stage ``fn`` that are the same at every stage: the weights (and the
    exact Hessian's scale, or the line search's step)."""
    return tuple(fn.index_in(name) for name in ("Q", "R", "alpha", "gamma") if name in fn.name_in())


class Chunked:
    """The sweeps as ``fastcall.Sweep`` kernels, with numpy around them: the reference runner."""

    def __init__(self, model, N, hessian):
        self.N, self.exact = N, hessian == "exact"
        k = kernels(model, hessian)
        self.backward_sweep, self.update, self.first = (Sweep(k[name], accumulate=True, constant=_constants(k[name]))
                                                        for name in ("backward", "update", "first"))
        for sweep in (self.backward_sweep, self.update, self.first):
            sweep.prepare(N - 1)
        n = rows(N - 1)
        self._stages = {name: np.empty((n, k["backward"].nnz_out(name))) for name in BACKWARD_OUT[1:]}
        self._carries = np.empty((n, DIRECTION.size))
        self._outs = {name: np.empty((n, 1)) for name in UPDATE_OUT[1:]}

    def _set(self, sweep, name, value):
        sweep.set_constant(sweep.fn.index_in(name), value)

    def bind(self, cost):
        steps = self.N - 1
        for sweep in (self.backward_sweep, self.update, self.first):
            self._set(sweep, "Q", cost.Q.ravel())
            self._set(sweep, "R", cost.R.ravel())
        self.xr_rev = np.ascontiguousarray(cost.x_ref[steps - 1 :: -1])
        self.ur_rev = np.ascontiguousarray(cost.u_ref[steps - 1 :: -1])
        self.xr, self.ur = cost.x_ref[:steps], cost.u_ref[:steps]

    def backward(self, carry, x, u, alpha, K, sigma, keep=False):
        """The backward sweep from ``carry`` at the last sample (``end_carry``): writes ``K (N-1, 4)`` and
        ``sigma (N-1,)``; returns ``(dJ, min Huu)`` (``-inf`` when some Huu is not finite). ``keep`` is for
        ``Fused``."""
        steps = self.N - 1
        if self.exact:
            self._set(self.backward_sweep, "alpha", alpha)
        x_rev = np.ascontiguousarray(x[steps - 1 :: -1])
        u_rev = np.ascontiguousarray(u[::-1])
        self.backward_sweep(carry, x_rev, u_rev, self.xr_rev, self.ur_rev, carries=False,
                            out=list(self._stages.values()))
        stages = {name: a[steps - 1 :: -1] for name, a in self._stages.items()}  # in time order
        K[:] = stages["K"]
        sigma[:] = stages["sigma"][:, 0]
        Huu = stages["Huu"]
        min_huu = float(np.min(Huu)) if np.all(np.isfinite(Huu)) else -np.inf
        return float(stages["slope"].sum()), min_huu

    def rollout(self, x, u, K, sigma, gamma, x_new, u_new, du=None, kept=False):
        """The closed-loop update into ``x_new (N, 4)``, ``u_new (N-1,)`` (and the direction's ``du``):
        returns the sums of the stage costs and of their differences (the terminal ones not included)."""
        steps = self.N - 1
        x_new[0] = x[0]
        outs = [self._outs[name] for name in ("un", "cost", "diff")]
        if du is not None:
            self._set(self.first, "gamma", gamma)
            self.first(np.concatenate([x[0], np.zeros(NX)]), x[:-1], u, K, sigma, self.xr, self.ur,
                       out=[self._carries, *outs, self._outs["du"]])
            x_new[1:] = DIRECTION.view(self._carries[:steps])["xn"]
            du[:] = self._outs["du"][:steps, 0]
        else:
            self._set(self.update, "gamma", gamma)
            self.update(x[0], x[:-1], u, K, sigma, self.xr, self.ur, out=[x_new[1:], *outs])
        u_new[:] = self._outs["un"][:steps, 0]
        with np.errstate(all="ignore"):
            return self._outs["cost"][:steps].sum(), self._outs["diff"][:steps].sum()


# --------------------------------------------------------------------------
# The fused runner: C loops around CasADi's generated stages.
# --------------------------------------------------------------------------

_DRIVER = r"""
#include <string.h>
typedef casadi_int nk_int;

CASADI_SYMBOL_EXPORT int nk_work(nk_int* sizes) {
  /* the largest work of the stages, which the loops below hold on their stack */
  int (*work[4])(casadi_int*, casadi_int*, casadi_int*, casadi_int*) =
    {NK_BACKWARD_work, nk_stage_update_work, nk_stage_first_work, nk_stage_first_jac_work};
  int k;
  for (k = 0; k < 4; ++k) {
    casadi_int a, r, i, w;
    work[k](&a, &r, &i, &w);
    if (a > sizes[0]) sizes[0] = a;
    if (r > sizes[1]) sizes[1] = r;
    if (i > sizes[2]) sizes[2] = i;
    if (w > sizes[3]) sizes[3] = w;
  }
  return 0;
}

/* the backward sweep, stages n-1 .. 0, from carry (the last sample's):
   K (n, 4), sigma (n), the stages' dJ terms (n) and, when A is not NULL, the Jacobians A (n, 16), B (n, 4);
   out[0] = min Huu (-inf when one is not finite) */
CASADI_SYMBOL_EXPORT int nk_sweep_backward(nk_int n, const double* x, const double* u, const double* xr,
                                           const double* ur, const double* Q, const double* R,
                                           const double* alpha, const double* carry, double* K, double* sigma,
                                           double* slope, double* A, double* B, double* out) {
  const casadi_real* arg[NK_ARG];
  casadi_real* res[NK_RES];
  casadi_int iw[NK_IW];
  casadi_real w[NK_W];
  double c[2][NK_CARRY], huu, lowest = 1.0 / 0.0;
  int a = 0, finite = 1;
  nk_int t;
  memcpy(c[0], carry, sizeof(c[0]));
  for (t = n - 1; t >= 0; --t) {
    arg[0] = c[a]; arg[1] = x + 4 * t; arg[2] = u + t; arg[3] = xr + 4 * t; arg[4] = ur + t; arg[5] = Q;
    arg[6] = R; arg[7] = alpha;
    res[0] = c[1 - a]; res[1] = K + 4 * t; res[2] = sigma + t; res[3] = &huu; res[4] = slope + t;
    res[5] = A ? A + 16 * t : 0; res[6] = A ? B + 4 * t : 0;
    if (NK_BACKWARD(arg, res, iw, w, 0)) return 1;
    if (!(huu - huu == 0)) finite = 0;
    else if (huu < lowest) lowest = huu;
    a = 1 - a;
  }
  out[0] = finite ? lowest : -1.0 / 0.0;
  return 0;
}

/* the closed-loop update: xn (n+1, 4) from x[0], un (n), the stages' costs and differences (n);
   with du (n), the direction too, with the Jacobians A, B of the backward sweep, or computed when A is NULL */
CASADI_SYMBOL_EXPORT int nk_sweep_rollout(nk_int n, const double* x, const double* u, const double* K,
                                          const double* sigma, const double* xr, const double* ur, const double* Q,
                                          const double* R, double gamma, const double* A, const double* B,
                                          double* xn, double* un, double* du, double* cost, double* diff) {
  const casadi_real* arg[NK_ARG];
  casadi_real* res[NK_RES];
  casadi_int iw[NK_IW];
  casadi_real w[NK_W];
  double dx[2][4] = {{0., 0., 0., 0.}, {0., 0., 0., 0.}};
  int a = 0, k;
  nk_int t;
  memcpy(xn, x, 4 * sizeof(double));
  for (t = 0; t < n; ++t) {
    k = 0;
    arg[k++] = xn + 4 * t;
    if (du) arg[k++] = dx[a];
    arg[k++] = x + 4 * t; arg[k++] = u + t; arg[k++] = K + 4 * t; arg[k++] = sigma + t; arg[k++] = xr + 4 * t;
    arg[k++] = ur + t; arg[k++] = Q; arg[k++] = R; arg[k++] = &gamma;
    if (du && A) {
      arg[k++] = A + 16 * t;
      arg[k++] = B + 4 * t;
    }
    k = 0;
    res[k++] = xn + 4 * (t + 1);
    if (du) res[k++] = dx[1 - a];
    res[k++] = un + t; res[k++] = cost + t; res[k++] = diff + t;
    if (du) res[k++] = du + t;
    if (!du) {
      if (nk_stage_update(arg, res, iw, w, 0)) return 1;
    } else if (A) {
      if (nk_stage_first(arg, res, iw, w, 0)) return 1;
    } else if (nk_stage_first_jac(arg, res, iw, w, 0)) {
      return 1;
    }
    a = 1 - a;
  }
  return 0;
}
"""


def _fused_functions(model, exact):
    """The stages of ``Fused``, with one output per quantity and their common subexpressions merged
    (``casadi.cse``: the exact Hessian's second derivatives share the Jacobians' sines and cosines)."""
    inputs, carry_new, stage, AB = _backward_stage(model, exact)
    name = "nk_stage_backward" + ("_exact" if exact else "")
    functions = [ca.Function(name, inputs, ca.cse([carry_new, *stage, *AB]))]
    for name, with_direction, jacobians in (("nk_stage_update", False, False), ("nk_stage_first", True, True),
                                            ("nk_stage_first_jac", True, False)):
        carry_in, stage_in, carry_out, outs = _update_stage(model, with_direction, jacobians)
        functions.append(ca.Function(name, carry_in + stage_in, ca.cse(carry_out + outs)))
    return functions


def _check(lib, functions, sizes):
    """Whether the work of the loaded stages fits the loops' buffers (the library's first evaluation)."""
    need = (ctypes.c_longlong * 4)(0, 0, 0, 0)
    lib.nk_work(need)
    return all(n <= s for n, s in zip(need, sizes))


@functools.lru_cache(maxsize=32)
def _library(model, exact):
    """The compiled fused sweeps of a model (``ctypes.CDLL``), or None without a compiler."""
    functions = _fused_functions(model, exact)
    sizes = (max(f.sz_arg() for f in functions) + 1, max(f.sz_res() for f in functions) + 1,
             max(f.sz_iw() for f in functions) + 1, max(f.sz_w() for f in functions) + 1)
    defines = dict(NK_ARG=sizes[0], NK_RES=sizes[1], NK_IW=sizes[2], NK_W=sizes[3],
                   NK_CARRY=(EXACT if exact else RECURSION).size)
    code = "\n".join([fastcall.c_code("newton_fused", functions)]
                     + [f"#define {k} {v}" for k, v in defines.items()]
                     + [_DRIVER.replace("NK_BACKWARD", functions[0].name())])
    name = "newton_fused" + ("_exact" if exact else "")
    lib = fastcall.library(name, code, lambda lib: _check(lib, functions, sizes))
    if lib is None:
        return None
    P, N, D = ctypes.c_void_p, ctypes.c_longlong, ctypes.c_double
    lib.nk_sweep_backward.argtypes = [N] + [P] * 14
    lib.nk_sweep_rollout.argtypes = [N] + [P] * 8 + [D] + [P] * 7
    return lib


def _address(a):
    return a.ctypes.data


class _Addresses:
    """The data addresses of recently passed arrays (``a.ctypes.data`` costs a microsecond; an iteration
    passes the same dozen arrays several times). Holds the last ``size`` arrays, so an id is never reused."""

    def __init__(self, size=24):
        self.size, self.known = size, {}

    def __call__(self, a):
        entry = self.known.get(id(a))
        if entry is None or entry[0] is not a:
            if len(self.known) >= self.size:
                self.known.clear()
            entry = self.known[id(a)] = (a, a.ctypes.data)
        return entry[1]


class Fused:
    """The sweeps as the C loops of ``_DRIVER`` (see the module docstring); ``available`` says whether the
    library compiled. Arrays are passed by address: C-contiguous float arrays of the documented shapes."""

    def __init__(self, model, N, hessian):
        self.N, self.exact = N, hessian == "exact"
        self.lib = _library(model, self.exact)
        n = N - 1
        self._slope, self._cost, self._diff = np.empty(n), np.empty(n), np.empty(n)
        self._A, self._B = np.empty((n, NX * NX)), np.empty((n, NX))  # the Jacobians kept for the first rollout
        self._min_huu, self._alpha = np.zeros(1), np.zeros(1)
        self._scratch = [_address(a) for a in (self._slope, self._cost, self._diff, self._A, self._B,
                                                self._min_huu, self._alpha)]
        self._kept = None  # the addresses of the (x, u) whose Jacobians _A, _B hold
        self._address = _Addresses()

    @property
    def available(self):
        return self.lib is not None

    def bind(self, cost):
        self._refs = [np.ascontiguousarray(a, dtype=float) for a in (cost.x_ref, cost.u_ref, cost.Q, cost.R)]
        self._ref_addresses = [_address(a) for a in self._refs]
        self._kept = None

    def backward(self, carry, x, u, alpha, K, sigma, keep=False):
        """As ``Chunked.backward``; ``keep`` keeps the Jacobians for a rollout with ``kept=True``."""
        slope, _, _, A, B, min_huu, p_alpha = self._scratch
        xr, ur, Q, R = self._ref_addresses
        address = self._address
        self._alpha[0] = alpha
        px, pu = address(x), address(u)
        status = self.lib.nk_sweep_backward(self.N - 1, px, pu, xr, ur, Q, R, p_alpha, address(carry), address(K),
                                            address(sigma), slope, A if keep else None, B, min_huu)
        if status:
            raise RuntimeError(f"the fused backward sweep failed with status {status}")
        self._kept = (px, pu) if keep else None
        with np.errstate(all="ignore"):
            return float(self._slope.sum()), float(self._min_huu[0])

    def rollout(self, x, u, K, sigma, gamma, x_new, u_new, du=None, kept=False):
        """As ``Chunked.rollout``; ``kept`` propagates the direction with the Jacobians of the last
        ``backward(..., keep=True)``, which must have been at this ``(x, u)``."""
        _, cost, diff, A, B, _, _ = self._scratch
        xr, ur, Q, R = self._ref_addresses
        address = self._address
        px, pu = address(x), address(u)
        use_kept = du is not None and kept and self._kept == (px, pu)
        status = self.lib.nk_sweep_rollout(self.N - 1, px, pu, address(K), address(sigma), xr, ur, Q, R, gamma,
                                           A if use_kept else None, B, address(x_new), address(u_new),
                                           None if du is None else address(du), cost, diff)
        if status:
            raise RuntimeError(f"the fused rollout failed with status {status}")
        with np.errstate(all="ignore"):
            return self._cost.sum(), self._diff.sum()
