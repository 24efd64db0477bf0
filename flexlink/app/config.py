"""Every default of every task, and the frozen, validated configuration of one run.

A run's configuration is built in three layers (``build``):

1. the defaults: the dataclass defaults below, which take the constants of
   the modules that own them (Task 2's weights from ``cost``, the horizon and
   the transition from ``reference_curve``, Newton's tolerance from
   ``newton``, ...); no default is typed twice;
2. an optional TOML file (``--config FILE.toml``), whose tables mirror
   ``Config.to_dict()``: top-level ``set``, ``dt``, ``method``, and the tables
   ``[params]``, ``[newton]``, ``[task1]``, ``[task1_compare]``, ``[task2]``,
   ``[tracking]``, ``[mpc]``, ``[animation]``;
3. the command-line flags.

Each layer is validated as it is applied: a bad value raises
``errors.InputError`` naming where it came from (the flag or the file and
key), the field and the value; the checks across fields follow once the
configuration is complete (``Config.check``).

Each task reads a *slice* of the configuration (``Config.slice(task)``): what
its results depend on, upstream tasks included. A result file stores its
slice and the slice's fingerprint; a reader reuses the file only when the
stored slice equals the one the run needs. A configuration whose slice
differs from the default one writes under a sub-folder named after the
settings that differ (``Config.tag(task)``, e.g. ``terminal-dare``), so that
runs with other settings never overwrite the default results and figures.
"""

import dataclasses
import functools
import hashlib
import json
import math
import pathlib
import tomllib

import numpy as np

from cost import Q_TASK2, R_TASK2
from dynamics import DT, METHODS, PARAM_NAMES, PARAMETER_SETS, Params
from equilibrium import equilibria
from flexlink.app.limits import GIF_MAX_DELAY_S, GIF_MAX_FPS, GIF_MAX_PIXELS, GIF_MIN_FPS
from flexlink.base.errors import InputError
from flexlink.loop.metrics import SETTLE_TOL, SETTLE_WINDOW
from flexlink.solvers.estimator import MEASUREMENTS
from flexlink.solvers.newton import HESSIANS, MAX_ITER, TOL
from flexlink.solvers.nmpc import KINDS, SQP_ITERATIONS
from reference_curve import REFERENCES, T_DEFAULT, TRANSITION
from solver_MPC import QP_SOLVERS, TERMINALS

TASKS = ("task1", "task1_compare", "task2", "task3", "task4", "task5")
SOURCES = ("task3", "task4")
ESTIMATORS = ("auto", "on", "off")  # tracking.estimator: "auto" runs the filter with measure = positions or offset_free
REPORT_PERTURBATIONS = {  # the report's initial perturbations of Tasks 3 and 4 [rad, rad, rad/s, rad/s]
    "task3": (0.441, 0.055, 0.413, 0.123),
    "task4": (0.286, 0.452, 0.402, 0.247),
}
U_BOUNDS_SET1 = (-1.5, 15.0)  # the report's torque bounds for Set 1 [N m]; scaled with u_eq2 for other sets
MAX_TAG = 80  # longest sub-folder name; longer ones are cut and end with a hash


# --------------------------------------------------------------------------
# Validation helpers: each raises InputError naming the field and the value.
# --------------------------------------------------------------------------


def _real(name, value, low=None, low_open=False, high=None):
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise InputError(f"{name} must be a number, got {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise InputError(f"{name} must be finite, got {value!r}")
    if low is not None and (value <= low if low_open else value < low):
        raise InputError(f"{name} must be {'>' if low_open else '>='} {low:g}, got {value!r}")
    if high is not None and value > high:
        raise InputError(f"{name} must be <= {high:g}, got {value!r}")
    return value


def _integer(name, value, low):
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise InputError(f"{name} must be an integer, got {value!r}")
    if value < low:
        raise InputError(f"{name} must be at least {low}, got {value!r}")
    return int(value)


def _choice(name, value, choices):
    if value not in choices:
        raise InputError(f"{name} must be one of {', '.join(map(str, choices))}, got {value!r}")
    return value


def _vector(name, value, size, low=None, low_open=False):
    if isinstance(value, (str, bytes)) or not hasattr(value, "__len__") or len(value) != size:
        raise InputError(f"{name} must be {size} numbers, got {value!r}")
    return tuple(_real(f"{name}[{i}]", v, low, low_open) for i, v in enumerate(value))


def _set_number(value):
    """A parameter set's number: an integer (not a bool, not 2.0) among ``PARAMETER_SETS``."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise InputError(f"set must be an integer, one of {', '.join(map(str, sorted(PARAMETER_SETS)))}, "
                         f"got {value!r}")
    return _choice("set", value, sorted(PARAMETER_SETS))


def _optional(check, name, value, *args, **kwargs):
    return None if value is None else check(name, value, *args, **kwargs)


def _weights(obj, prefix):
    """Validate the diagonal weights ``Q``, ``R``, ``QT`` of ``obj`` (frozen dataclass) in place."""
    object.__setattr__(obj, "Q", _vector(f"{prefix}Q", obj.Q, 4, low=0.0))
    object.__setattr__(obj, "R", _real(f"{prefix}R", obj.R, low=0.0, low_open=True))
    object.__setattr__(obj, "QT", _optional(_vector, f"{prefix}QT", obj.QT, 4, low=0.0))


class _WeightsMixin:
    def matrices(self):
        """``(Q (4, 4), R (1, 1), QT (4, 4))``; ``QT = Q`` when not set."""
        Q = np.diag(self.Q)
        return Q, np.array([[self.R]]), (Q.copy() if self.QT is None else np.diag(self.QT))


# --------------------------------------------------------------------------
# The configuration, one frozen dataclass per concern.
# --------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class NewtonSettings:
    """Newton's method of Tasks 1 and 2 (the scripts allow 50 iterations; Gauss-Newton needs 20 at T = 10 s)."""

    tol: float = TOL  # stop when ||du||_2 <= tol [N m]
    max_iter: int = MAX_ITER
    hessian: str = HESSIANS[0]  # "gauss-newton", or "exact"

    def __post_init__(self):
        object.__setattr__(self, "tol", _real("newton.tol", self.tol, 0.0, low_open=True))
        object.__setattr__(self, "max_iter", _integer("newton.max_iter", self.max_iter, 0))
        _choice("newton.hessian", self.hessian, HESSIANS)


@dataclasses.dataclass(frozen=True)
class Case(_WeightsMixin):
    """One trajectory-generation problem (Task 1, its comparison, or Task 2). Weights are diagonals."""

    reference: str  # "step" or "smooth"
    T: float = T_DEFAULT  # horizon [s]
    Q: tuple = Q_TASK2
    R: float = R_TASK2
    QT: tuple = None  # None: QT = Q
    window: tuple = None  # smooth reference only: transition [t_start, t_end] [s]; None: TRANSITION scaled to T

    def __post_init__(self):
        _choice("reference", self.reference, REFERENCES)
        object.__setattr__(self, "T", _real("T", self.T, 0.0, low_open=True))
        _weights(self, "")
        if self.window is not None:
            window = _vector("window", self.window, 2, low=0.0)
            if not window[0] < window[1] <= self.T:
                raise InputError(f"window must satisfy 0 <= t_start < t_end <= T = {self.T:g} s, got {window}")
            object.__setattr__(self, "window", window)

    @property
    def transition(self):
        """The smooth reference's transition window [s]: ``window``, or the report's fractions of ``T``."""
        if self.window is not None:
            return self.window
        scale = self.T / T_DEFAULT
        return (TRANSITION[0] * scale, TRANSITION[1] * scale)


@dataclasses.dataclass(frozen=True)
class TrackingSettings(_WeightsMixin):
    """Tasks 3 and 4: the TV-LQR's weights (Task 2's by default), the perturbation, the scenarios."""

    Q: tuple = Q_TASK2
    R: float = R_TASK2
    QT: tuple = None
    perturbation: object = "report"  # "report" (the report's vector of the task), "random" (seeded), or 4 numbers
    seed: int = 0  # of the random perturbation, the trials and the noise
    settle_tol: float = SETTLE_TOL  # "settled": largest |e| over the last settle_window seconds below this
    settle_window: float = SETTLE_WINDOW  # [s]
    trials: int = 0  # robustness study: seeded perturbations from U[0, perturbation_high]^4
    perturbation_high: float = 0.5
    pulse: bool = False  # scenario: a torque pulse on the plant
    pulse_amplitude: float = 3.0  # [N m]
    pulse_duration: float = 0.2  # [s], starting with the transition window
    mass_mismatch: float = None  # plant masses and inertias larger by this fraction (every closed loop)
    stiffness_mismatch: float = None  # plant stiffness k larger by this fraction
    friction_mismatch: float = None  # plant frictions f1, f2 larger by this fraction
    measure: str = "full"  # what the controller sees: "full" (the state) or "positions" (th1, th2)
    noise: tuple = None  # sigma of the measurement noise [rad, rad/s]: one number, or one per measured state
    torque_noise: float = 0.0  # sigma of a noise on the applied torque [N m]
    estimator: str = "auto"  # "on", "off", or "auto": on with --measure positions or --offset-free
    offset_free: bool = False  # estimate a constant input disturbance and cancel it
    kf_noise: tuple = None  # the filter's measurement sigma(s) (default: noise, at least KF_NOISE_FLOOR)
    kf_process: float = 1e-4  # the filter's process-noise sigma on each velocity per step [rad/s]
    kf_disturbance: float = 1e-3  # the filter's random-walk sigma of the disturbance per step [N m]

    def __post_init__(self):
        _weights(self, "tracking.")
        p = self.perturbation
        if not (isinstance(p, str) and p in ("report", "random")):
            object.__setattr__(self, "perturbation", _vector("perturbation", p, 4))
        object.__setattr__(self, "seed", _integer("seed", self.seed, 0))
        object.__setattr__(self, "settle_tol", _real("settle_tol", self.settle_tol, 0.0, low_open=True))
        object.__setattr__(self, "settle_window", _real("settle_window", self.settle_window, 0.0, low_open=True))
        object.__setattr__(self, "trials", _integer("trials", self.trials, 0))
        object.__setattr__(self, "perturbation_high",
                           _real("perturbation_high", self.perturbation_high, 0.0, low_open=True))
        if not isinstance(self.pulse, bool):
            raise InputError(f"pulse must be true or false, got {self.pulse!r}")
        object.__setattr__(self, "pulse_amplitude", _real("pulse_amplitude", self.pulse_amplitude))
        object.__setattr__(self, "pulse_duration", _real("pulse_duration", self.pulse_duration, 0.0, low_open=True))
        for name in ("mass_mismatch", "stiffness_mismatch", "friction_mismatch"):
            object.__setattr__(self, name, _optional(_real, name, getattr(self, name), -1.0, low_open=True))
        _choice("measure", self.measure, MEASUREMENTS)
        measured = 4 if self.measure == "full" else 2
        for name in ("noise", "kf_noise"):
            value = getattr(self, name)
            if value is not None:
                value = (value,) if isinstance(value, (int, float, bool)) else value
                if isinstance(value, (str, bytes)) or not hasattr(value, "__len__"):
                    raise InputError(f"{name} must be one number or a list of numbers, got {value!r}")
                if len(value) not in (1, measured):
                    raise InputError(f"{name} must be 1 or {measured} numbers for measure = {self.measure}, "
                                     f"got {value!r}")
                object.__setattr__(self, name, _vector(name, value, len(value), low=0.0))
        object.__setattr__(self, "torque_noise", _real("torque_noise", self.torque_noise, 0.0))
        _choice("estimator", self.estimator, ESTIMATORS)
        if not isinstance(self.offset_free, bool):
            raise InputError(f"offset_free must be true or false, got {self.offset_free!r}")
        if self.estimator == "off" and (self.measure == "positions" or self.offset_free):
            raise InputError("estimator = off needs measure = full and no offset_free: the controller must see "
                             "the whole state")
        object.__setattr__(self, "kf_process", _real("kf_process", self.kf_process, 0.0, low_open=True))
        object.__setattr__(self, "kf_disturbance", _real("kf_disturbance", self.kf_disturbance, 0.0, low_open=True))

    @property
    def uses_estimator(self):
        """Whether the loop runs the Kalman filter (``estimator``, or its "auto" rule)."""
        return self.estimator == "on" or (self.estimator == "auto" and (self.measure == "positions"
                                                                         or self.offset_free))

    def sigmas(self, name="noise"):
        """Per measured state: the measurement noise (``noise``) or the filter's assumption (``kf_noise``)."""
        measured = 4 if self.measure == "full" else 2
        value = getattr(self, name)
        if value is None:
            return np.zeros(measured)
        return np.broadcast_to(np.array(value, dtype=float), (measured,)).copy()

    def delta(self, task):
        """The initial perturbation ``(4,)`` of ``task`` ("task3" or "task4")."""
        if self.perturbation == "report":
            return np.array(REPORT_PERTURBATIONS[task])
        if self.perturbation == "random":
            return np.random.default_rng(self.seed).uniform(0.0, self.perturbation_high, 4)
        return np.array(self.perturbation)


@dataclasses.dataclass(frozen=True)
class MPCSettings(_WeightsMixin):
    """Task 4's MPC: the LTV MPC (``kind = "ltv"``) or the non-linear MPC by real-time iteration."""

    Q: tuple = (200.0, 200.0, 1.0, 1.0)
    R: float = 0.1
    QT: tuple = None  # only with terminal = "Q": the terminal weight (default Q)
    horizon: int = 25  # [steps] (0.125 s at dt = 5 ms)
    terminal: str = "cost-to-go"  # "cost-to-go" (Riccati P_{t+H}), "Q" (the report's code) or "dare"
    u_min: float = None  # [N m]; None: U_BOUNDS_SET1 scaled with u_eq2
    u_max: float = None
    solver: str = QP_SOLVERS[0]  # "auto": solver_MPC picks the window QP's path by the horizon
    kind: str = KINDS[0]  # "ltv" (solver_MPC) or "nonlinear" (solvers.nmpc, the same window problem)
    sqp_iterations: int = SQP_ITERATIONS  # nonlinear only: QPs per step at most (1: the real-time iteration)

    def __post_init__(self):
        _weights(self, "mpc.")
        object.__setattr__(self, "horizon", _integer("horizon", self.horizon, 1))
        _choice("terminal", self.terminal, TERMINALS)
        object.__setattr__(self, "u_min", _optional(_real, "u_min", self.u_min))
        object.__setattr__(self, "u_max", _optional(_real, "u_max", self.u_max))
        _choice("solver", self.solver, QP_SOLVERS)
        _choice("kind", self.kind, KINDS)
        object.__setattr__(self, "sqp_iterations", _integer("sqp_iterations", self.sqp_iterations, 1))

    @property
    def label(self):
        """The MPC's name in tables and titles: ``LTV MPC``, ``NMPC RTI`` (the real-time iteration) or
        ``NMPC SQP N`` (at most ``N`` QPs a step)."""
        if self.kind == "ltv":
            return "LTV MPC"
        return "NMPC RTI" if self.sqp_iterations == 1 else f"NMPC SQP {self.sqp_iterations}"


@dataclasses.dataclass(frozen=True)
class AnimationSettings:
    """Task 5's GIF."""

    source: str = "task3"  # the closed loop replayed: "task3" (TV-LQR) or "task4" (MPC)
    skip: int = None  # every skip-th sample; None: the smallest giving real-time frames
    fps: float = None  # None: real time
    dpi: int = 80
    size: tuple = (5.0, 5.0)  # [in]
    torque_bar: bool = False

    def __post_init__(self):
        _choice("source", self.source, SOURCES)
        object.__setattr__(self, "skip", _optional(_integer, "skip", self.skip, 1))
        object.__setattr__(self, "fps", _optional(_real, "fps", self.fps, GIF_MIN_FPS, high=GIF_MAX_FPS))
        object.__setattr__(self, "dpi", _integer("dpi", self.dpi, 10))
        object.__setattr__(self, "size", _vector("size", self.size, 2, low=1.0))
        pixels = self.size[0] * self.dpi * self.size[1] * self.dpi
        if not pixels <= GIF_MAX_PIXELS:
            largest = int(math.sqrt(GIF_MAX_PIXELS / (self.size[0] * self.size[1])))
            fix = (f"the largest dpi for this size is {largest}" if largest >= 10 else
                   "this size is too large at any dpi (at least 10)")
            raise InputError(f"size x dpi = {self.size[0]:g} x {self.size[1]:g} in at {self.dpi} dpi gives "
                             f"{pixels / 1e6:.3g} Mpx a frame, more than the {GIF_MAX_PIXELS / 1e6:g} Mpx a GIF "
                             f"frame may have; {fix}")
        if not isinstance(self.torque_bar, bool):
            raise InputError(f"torque_bar must be true or false, got {self.torque_bar!r}")


def _task1_compare():
    return Case("step", T=10.0, Q=(100.0, 100.0, 0.1, 0.1), R=0.1)


@dataclasses.dataclass(frozen=True)
class Config:
    """The configuration of one run. Build it with ``build``; every field is validated."""

    param_set: int = 1
    params: Params = None  # None: PARAMETER_SETS[param_set]
    dt: float = DT  # [s]
    method: str = "euler"
    newton: NewtonSettings = dataclasses.field(default_factory=NewtonSettings)
    task1: Case = dataclasses.field(default_factory=lambda: Case("step"))
    task1_compare: Case = dataclasses.field(default_factory=_task1_compare)
    task2: Case = dataclasses.field(default_factory=lambda: Case("smooth"))
    tracking: TrackingSettings = dataclasses.field(default_factory=TrackingSettings)
    mpc: MPCSettings = dataclasses.field(default_factory=MPCSettings)
    animation: AnimationSettings = dataclasses.field(default_factory=AnimationSettings)

    def __post_init__(self):
        _set_number(self.param_set)
        if self.params is None:
            object.__setattr__(self, "params", PARAMETER_SETS[self.param_set])
        elif not isinstance(self.params, Params):
            raise InputError(f"params must be a dynamics.Params, got {type(self.params).__name__}")
        object.__setattr__(self, "dt", _real("dt", self.dt, 0.0, low_open=True))
        _choice("method", self.method, METHODS)

    def check(self):
        """The checks across fields, once every layer is applied (``build`` calls it); returns ``self``."""
        for name in ("task1", "task1_compare", "task2"):
            T = self.case(name).T
            if round(T / self.dt) < 2:
                raise InputError(f"T must hold at least two samples of dt = {self.dt:g} s, got T = {T:g}",
                                 field=f"{name}.T")
        self._check_windows()
        self._check_animation()
        u_min, u_max = self.torque_bounds()
        if not u_min < u_max:
            given = [name for name in ("u_min", "u_max") if getattr(self.mpc, name) is not None]
            default = "" if len(given) == 2 else (f" (the default {'u_max' if given == ['u_min'] else 'u_min'} "
                                                  f"of these parameters)")
            raise InputError(f"u_min must be below u_max, got {u_min:g} >= {u_max:g}{default}",
                             field=f"mpc.{given[-1]}")
        if self.mpc.kind == "ltv" and self.mpc.sqp_iterations != SQP_ITERATIONS:
            raise InputError(f"sqp_iterations = {self.mpc.sqp_iterations} needs mpc.kind = nonlinear: the LTV MPC "
                             "solves one QP a step", field="mpc.sqp_iterations")
        return self

    def _check_windows(self):
        """Each smooth reference's transition window lies inside its horizon (a short T has no room)."""
        for name in ("task1", "task1_compare", "task2"):
            case = self.case(name)
            if case.reference != "smooth":
                continue
            t_final = (round(case.T / self.dt) - 1) * self.dt
            a, b = case.transition
            if not 0 <= a < b <= t_final:
                fields = (f"{name}.T", f"{name}.window")
                raise InputError(f"T = {case.T:g} s ends at t = {t_final:g} s, before the end of the transition "
                                 f"window [{a:g}, {b:g}] s: choose a longer T or a window inside [0, {t_final:g}] s",
                                 field=fields)

    def _check_animation(self):
        """The GIF's frames are whole centiseconds of at most ``GIF_MAX_DELAY_S`` each."""
        a = self.animation
        if a.skip is None or a.fps is not None:
            return
        if 100 * a.skip * self.dt < 1 - 1e-9:
            raise InputError(f"skip = {a.skip} gives frames of {a.skip * self.dt:g} s, shorter than the "
                             f"0.01 s a GIF can show; choose skip >= {math.ceil(0.01 / self.dt - 1e-9)} or an fps",
                             field="animation.skip")
        if a.skip * self.dt > GIF_MAX_DELAY_S:
            raise InputError(f"skip = {a.skip} gives frames of {a.skip * self.dt:g} s, longer than the "
                             f"{GIF_MAX_DELAY_S:g} s a GIF frame can last; the largest skip is "
                             f"{int(GIF_MAX_DELAY_S / self.dt)}", field="animation.skip")

    def torque_bounds(self):
        """Task 4's torque bounds ``(u_min, u_max)`` [N m]: the configured ones, or the report's Set 1
        bounds ``U_BOUNDS_SET1`` scaled with ``u_eq2`` of the parameters."""
        return _torque_bounds(self.params, self.mpc.u_min, self.mpc.u_max)

    # ---- views -----------------------------------------------------------

    def case(self, task):
        """The trajectory problem of ``"task1"``, ``"task1_compare"`` or ``"task2"``."""
        return getattr(self, task)

    def to_dict(self):
        """Plain nested dict (JSON and TOML friendly) of the whole configuration."""
        out = {"set": self.param_set, "params": dict(zip(PARAM_NAMES, self.params.as_array().tolist())),
               "dt": self.dt, "method": self.method}
        for name in ("newton", "task1", "task1_compare", "task2", "tracking", "mpc", "animation"):
            out[name] = _plain(dataclasses.asdict(getattr(self, name)))
        return out

    def slice(self, task):
        """The part of the configuration that ``task``'s results depend on, as a plain dict."""
        full = self.to_dict()
        common = {k: full[k] for k in ("set", "params", "dt", "method")}
        if task in ("task1", "task1_compare", "task2"):
            return {**common, "newton": full["newton"], task: full[task]}
        upstream = {**common, "newton": full["newton"], "task2": full["task2"], "tracking": full["tracking"]}
        if task == "task3":
            return upstream
        if task == "task4":
            return {**upstream, "mpc": full["mpc"]}
        if task == "task5":
            source = self.slice(self.animation.source)
            return {**source, "animation": full["animation"]}
        if task == "all":  # the studies and the report: every setting a task uses (the GIF's aside)
            return {k: v for k, v in full.items() if k != "animation"}
        raise InputError(f"task must be one of {', '.join(TASKS)}, got {task!r}")

    def fingerprint(self, task):
        """A short hash of ``slice(task)``: equal slices give equal fingerprints."""
        return fingerprint(self.slice(task))

    def differences(self, task, other=None):
        """``[(dotted.key, value)]`` where ``slice(task)`` differs from that of ``other``.

        The default ``other`` is the default configuration of the same parameter set, so that
        ``set = 2`` is one difference and only the parameter values overridden on top of the set
        are others.
        """
        if other is None:
            other = dataclasses.replace(DEFAULT, params=PARAMETER_SETS[self.param_set])
        extra = []
        if task == "task5" and self.animation.source != other.animation.source:
            # compare the source's own settings with the defaults of that source; the source is one difference
            extra = [("animation.source", self.animation.source)]
            other = dataclasses.replace(other, animation=dataclasses.replace(other.animation,
                                                                             source=self.animation.source))
        return sorted(_diff(self.slice(task), other.slice(task)) + extra)

    def tag(self, task):
        """The sub-folder of ``task``'s results and figures: ``""`` for the default slice, else the
        differing settings, sorted, as ``label-value`` joined by ``_`` (e.g. ``set-2_terminal-dare``)."""
        labels = sorted(_label(task, key, value) for key, value in self.differences(task))
        tag = "_".join(labels)
        if len(tag) > MAX_TAG:
            tag = tag[: MAX_TAG - 9].rstrip("_-,") + "_" + fingerprint(self.slice(task))[:8]
        return tag

    def described(self, task, skip=()):
        """The settings of ``task``'s slice that differ from the defaults, for a figure's title: ``"set 2,
        k = 0.8"`` (``""`` for the defaults); keys in ``skip`` are left out."""
        items = [_label(task, key, value, " = ") for key, value in self.differences(task) if key not in skip]
        return ", ".join(item.replace("set = ", "set ") for item in sorted(items))

    def folder(self, root, task, name=None):
        """``root/name/tag`` (figures) or ``root/tag`` (results, ``name=None``)."""
        folder = pathlib.Path(root) if name is None else pathlib.Path(root) / name
        tag = self.tag(task)
        return folder / tag if tag else folder



@functools.lru_cache(maxsize=64)
def _torque_bounds(params, u_min, u_max):
    if u_min is None or u_max is None:
        scale = equilibria(params)[1][1] / equilibria(PARAMETER_SETS[1])[1][1]
        u_min = U_BOUNDS_SET1[0] * scale if u_min is None else u_min
        u_max = U_BOUNDS_SET1[1] * scale if u_max is None else u_max
    return float(u_min), float(u_max)


DEFAULT = Config()


def _plain(value):
    """Tuples to lists, numpy scalars to Python numbers (for JSON and comparisons)."""
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    return value


def fingerprint(obj):
    """sha256 (16 hex digits) of the canonical JSON of ``obj``."""
    return hashlib.sha256(canonical_json(obj).encode()).hexdigest()[:16]


def canonical_json(obj):
    """JSON with sorted keys and exact floats (``repr``), the form stored in result files."""
    return json.dumps(_plain(obj), sort_keys=True, separators=(",", ":"))


def _diff(a, b, prefix=""):
    out = []
    for key in sorted(set(a) | set(b)):
        va, vb = a.get(key), b.get(key)
        path = f"{prefix}{key}"
        if isinstance(va, dict) and isinstance(vb, dict):
            out.extend(_diff(va, vb, path + "."))
        elif va != vb:
            out.append((path, va))
    return out


def first_difference(stored, needed):
    """``"key = stored, not needed"`` for the first key where two slices differ, or ``None``."""
    for path, value in _diff(stored, needed):
        other = _lookup(needed, path)
        return f"{path} = {short(value)}, not {short(other)}"
    return None


def _lookup(d, path):
    for part in path.split("."):
        if not isinstance(d, dict) or part not in d:
            return None
        d = d[part]
    return d


def short(value):
    """A number as short as ``:g`` when that is exact, else its full ``repr`` (tags must not merge values)."""
    if isinstance(value, float):
        text = f"{value:g}"
        return text if float(text) == value else repr(value)
    if isinstance(value, list):
        return "[" + ",".join(short(v) for v in value) + "]"
    return str(value)


# Labels of the folder tags. A task's own weights are plain Q, R, QT; upstream ones get a prefix.
_OWN = {"task1": "task1", "task1_compare": "task1_compare", "task2": "task2", "task3": "tracking", "task4": "mpc"}
_LABELS = {
    "set": "set", "dt": "dt", "method": "method", "newton.tol": "tol", "newton.max_iter": "max-iter",
    "newton.hessian": "hessian", "task1.T": "T", "task1_compare.T": "T-compare", "task2.T": "T",
    "task2.window": "window", "tracking.perturbation": "delta", "mpc.horizon": "horizon", "mpc.terminal": "terminal",
    "mpc.u_min": "u-min", "mpc.u_max": "u-max", "mpc.solver": "solver", "mpc.kind": "mpc",
}
_PREFIX = {"task1": "task1", "task1_compare": "compare", "task2": "nominal", "tracking": "tvlqr", "mpc": "mpc"}


def _label(task, key, value, sep="-"):
    parts = key.split(".")
    if parts[0] == "params":
        name = parts[1]
    elif key in _LABELS:
        name = _LABELS[key]
    elif parts[-1] in ("Q", "R", "QT"):
        name = parts[-1] if parts[0] == _OWN.get(task) else f"{_PREFIX[parts[0]]}-{parts[-1]}"
    else:
        name = parts[-1].replace("_", "-")
    if value is True:
        return name
    text = short(value).strip("[]").replace(" ", "")
    return f"{name}{sep}{text}"


# --------------------------------------------------------------------------
# Building a configuration from the defaults, a TOML file and flags.
# --------------------------------------------------------------------------

_SECTIONS = {
    "newton": NewtonSettings, "task1": Case, "task1_compare": Case, "task2": Case,
    "tracking": TrackingSettings, "mpc": MPCSettings, "animation": AnimationSettings,
}
_TOP = {"set": "param_set", "dt": "dt", "method": "method"}


def _fields(cls):
    return [f.name for f in dataclasses.fields(cls)]


def apply(config, path, value, source):
    """``config`` with the dotted ``path`` (e.g. ``"mpc.horizon"``, ``"params.k"``, ``"set"``) set to ``value``.

    ``source`` names where the value came from (a flag or ``FILE.toml [mpc] horizon``); a bad path or
    value raises ``InputError`` that starts with it.
    """
    try:
        return _apply(config, path, value)
    except InputError as err:
        raise InputError(f"{source}: {err}", field=path, source=source) from None


def _apply(config, path, value):
    parts = path.split(".")
    if len(parts) == 1 and parts[0] in _TOP:
        field = _TOP[parts[0]]
        if field == "param_set":
            # a new set replaces the parameter values too (overrides are applied after it)
            _set_number(value)
            return dataclasses.replace(config, param_set=value, params=PARAMETER_SETS[value])
        return dataclasses.replace(config, **{field: value})
    if parts[0] == "params" and len(parts) == 2:
        if parts[1] not in PARAM_NAMES:
            raise InputError(f"unknown parameter {parts[1]!r}; the fields are {', '.join(PARAM_NAMES)}")
        try:
            params = dataclasses.replace(config.params, **{parts[1]: value})
        except ValueError as err:  # Params validates its fields
            raise InputError(str(err)) from None
        return dataclasses.replace(config, params=params)
    if parts[0] in _SECTIONS and len(parts) == 2:
        section = getattr(config, parts[0])
        if parts[1] not in _fields(type(section)):
            raise InputError(f"unknown key {parts[1]!r} in [{parts[0]}]; the keys are "
                             f"{', '.join(_fields(type(section)))}")
        if isinstance(value, list):
            value = tuple(value)
        try:
            section = dataclasses.replace(section, **{parts[1]: value})
        except InputError as err:
            raise InputError(f"{parts[0]}.{err}" if not str(err).startswith(parts[0]) else str(err)) from None
        return dataclasses.replace(config, **{parts[0]: section})
    raise InputError(f"unknown setting {path!r}")


def read_toml(path, source=None):
    """The settings of a TOML file as ``[(dotted.path, value, source)]``, in file order.

    Raises ``InputError`` when the file cannot be read or parsed, naming the file.
    """
    path = pathlib.Path(path)
    source = source or str(path)
    try:
        data = tomllib.loads(path.read_text())
    except OSError as err:
        raise InputError(f"{source}: cannot read the file ({err.strerror or err})") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as err:
        raise InputError(f"{source}: not valid TOML ({err})") from None
    items = []
    for key, value in data.items():
        if isinstance(value, dict):
            for sub, v in value.items():
                if isinstance(v, dict):
                    raise InputError(f"{path}: [{key}] {sub}: nested tables are not settings")
                items.append((f"{key}.{sub}", v, f"{path}: [{key}] {sub}"))
        else:
            items.append((key, value, f"{path}: {key}"))
    # a new set must come first, so that [params] overrides apply to it
    return sorted(items, key=lambda item: item[0] != "set")


def toml_text(settings):
    """A TOML file of ``settings`` ``{dotted.path: value}`` in the tables of the configuration, which
    ``read_toml`` reads back to the same values (``None`` is left out: an absent key is the default)."""
    top, tables = [], {}
    for path, value in settings.items():
        if value is None:
            continue
        section, _, key = path.rpartition(".")
        (tables.setdefault(section, []) if section else top).append((key, value))
    lines = [f"{key} = {_toml_value(value)}" for key, value in top]
    for section, items in tables.items():
        lines += ["", f"[{section}]"] + [f"{key} = {_toml_value(value)}" for key, value in items]
    return "\n".join(lines) + "\n"


def _toml_value(value):
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    if isinstance(value, (float, np.floating)):
        if not math.isfinite(value):
            raise InputError(f"a TOML file cannot hold the number {value!r}")
        return repr(float(value))
    if isinstance(value, str):
        return json.dumps(value)  # JSON's escapes are TOML's basic-string escapes
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    raise InputError(f"a TOML file cannot hold {value!r}")


def read_params_file(path, source="--params"):
    """``[("params.<field>", value, source)]`` of a parameter file: the fields at the top or in ``[params]``."""
    items = []
    for key, value, where in read_toml(path, source=f"{source} {path}"):
        field = key.split(".", 1)[1] if key.startswith("params.") else key
        if field not in PARAM_NAMES:
            raise InputError(f"{where}: unknown parameter {field!r}; the fields are {', '.join(PARAM_NAMES)}")
        items.append((f"params.{field}", value, where))
    return items


def build(settings=(), toml=None, base=None):
    """The configuration: ``base`` (default: the defaults), then the TOML file ``toml``, then ``settings``.

    ``settings`` is a sequence of ``(dotted.path, value, source)``. Raises ``InputError``.
    """
    config = DEFAULT if base is None else base
    layered = (read_toml(toml) if toml is not None else []) + list(settings)
    # a set given anywhere resets the parameter values: apply sets first, then everything else in order
    for path, value, source in sorted(layered, key=lambda item: item[0] != "set"):
        config = apply(config, path, value, source)
    return config.check()
