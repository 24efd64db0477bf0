"""The settings of each concern, declared field by field (``schema``): Newton's method, a trajectory problem,
the tracking of Tasks 3 and 4, the MPC and the GIF.

Each default is taken from the module that owns it (Task 2's weights from ``cost``, the horizon and the
transition from ``reference_curve``, Newton's tolerance from ``newton``, ...); no default is typed twice.
"""

import dataclasses
import math

import numpy as np

from cost import Q_TASK2, R_TASK2
from flexlink.app.limits import GIF_MAX_FPS, GIF_MAX_PIXELS, GIF_MIN_FPS
from flexlink.app.schema import Choice, Either, Flag, Integer, Optional, Real, Settings, Sigmas, Vector, setting
from flexlink.base.errors import InputError
from flexlink.loop.metrics import SETTLE_TOL, SETTLE_WINDOW
from flexlink.solvers.estimator import MEASUREMENTS
from flexlink.solvers.newton import HESSIANS, MAX_ITER, TOL
from flexlink.solvers.nmpc import KINDS, SQP_ITERATIONS
from reference_curve import REFERENCES, T_DEFAULT, TRANSITION
from solver_MPC import QP_SOLVERS, TERMINALS

SOURCES = ("task3", "task4")
ESTIMATORS = ("auto", "on", "off")  # tracking.estimator: "auto" runs the filter with measure = positions or offset_free
REPORT_PERTURBATIONS = {  # the report's initial perturbations of Tasks 3 and 4 [rad, rad, rad/s, rad/s]
    "task3": (0.441, 0.055, 0.413, 0.123),
    "task4": (0.286, 0.452, 0.402, 0.247),
}

# Ranges that keep every solve in double precision: a weight above WEIGHT_MAX (or a weight ratio near 1e16) makes
# the Riccati equations singular, and a noise's sigma above SIGMA_MAX overflows its variance in the Kalman filter
WEIGHT_MAX = 1e12
SIGMA_MAX = 1e6  # [rad, rad/s, N m]
_SINGULAR = "a larger weight makes the Riccati equations singular in double precision"
_OVERFLOW = "a larger sigma overflows its variance"
WEIGHT = Vector(4, low=0.0, high=WEIGHT_MAX, why=_SINGULAR)
TORQUE_WEIGHT = Real(0.0, low_open=True, high=WEIGHT_MAX, why=_SINGULAR)
POSITIVE = Real(0.0, low_open=True)
SIGMA = Real(0.0, low_open=True, high=SIGMA_MAX, why=_OVERFLOW)
FRACTION = Optional(Real(-1.0, low_open=True, high=1e3, why="a larger one overflows the model's terms"))


class _Weights:
    def matrices(self):
        """``(Q (4, 4), R (1, 1), QT (4, 4))``; ``QT = Q`` when not set."""
        Q = np.diag(self.Q)
        return Q, np.array([[self.R]]), (Q.copy() if self.QT is None else np.diag(self.QT))


@dataclasses.dataclass(frozen=True)
class NewtonSettings(Settings):
    """Newton's method of Tasks 1 and 2 (the scripts allow 50 iterations; Gauss-Newton needs 20 at T = 10 s)."""

    tol: float = setting(TOL, POSITIVE, "N m", "stop when the descent direction's norm ||du||_2 is at most this")
    max_iter: int = setting(MAX_ITER, Integer(0), "", "the most iterations before Newton gives up")
    hessian: str = setting(HESSIANS[0], Choice(HESSIANS), "",
                           "the LQR's Hessians: the cost's (gauss-newton) or the Lagrangian's (exact)")


@dataclasses.dataclass(frozen=True)
class Case(_Weights, Settings):
    """One trajectory-generation problem (Task 1, its comparison, or Task 2). Weights are diagonals."""

    reference: str = setting("smooth", Choice(REFERENCES), "", "the reference: a step or the smooth trapezoid")
    T: float = setting(T_DEFAULT, POSITIVE, "s", "the horizon")
    Q: tuple = setting(Q_TASK2, WEIGHT, "", "the diagonal of the state weight")
    R: float = setting(R_TASK2, TORQUE_WEIGHT, "", "the torque weight")
    QT: tuple = setting(None, Optional(WEIGHT), "", "the diagonal of the terminal weight (default: Q)")
    window: tuple = setting(None, Optional(Vector(2, low=0.0)), "s",
                            "the smooth reference's transition [t_start, t_end] (default: the report's, scaled to T)")

    def validate(self):
        if self.window is not None and not self.window[0] < self.window[1] <= self.T:
            raise InputError(f"window must satisfy 0 <= t_start < t_end <= T = {self.T:g} s, got {self.window}")

    @property
    def transition(self):
        """The smooth reference's transition window [s]: ``window``, or the report's fractions of ``T``."""
        if self.window is not None:
            return self.window
        scale = self.T / T_DEFAULT
        return (TRANSITION[0] * scale, TRANSITION[1] * scale)


@dataclasses.dataclass(frozen=True)
class TrackingSettings(_Weights, Settings):
    """Tasks 3 and 4: the TV-LQR's weights (the parameter set's by default), the perturbation, the scenarios."""

    Q: tuple = setting(None, Optional(WEIGHT), "", "the diagonal of the TV-LQR's state weight (default: the "
                                                   "parameter set's, cost.TRACKING_WEIGHTS; Set 1: Task 2's)")
    R: float = setting(None, Optional(TORQUE_WEIGHT), "", "the TV-LQR's torque weight (default: the set's)")
    QT: tuple = setting(None, Optional(WEIGHT), "", "the TV-LQR's terminal weight (default: Q)")
    perturbation: object = setting("report", Either(("report", "random"), Vector(4)), "rad, rad, rad/s, rad/s",
                                   "the initial perturbation: the report's vector of the task, seeded random, "
                                   "or 4 numbers")
    seed: int = setting(0, Integer(0), "", "the seed of the random perturbation, the trials and the noise")
    settle_tol: float = setting(SETTLE_TOL, POSITIVE, "rad, rad/s",
                                "settled: the largest error over the last settle_window seconds is below this")
    settle_window: float = setting(SETTLE_WINDOW, POSITIVE, "s", "the time at the end over which settling is judged")
    trials: int = setting(0, Integer(0), "", "robustness study: seeded perturbations from U[0, perturbation_high]^4")
    perturbation_high: float = setting(0.5, POSITIVE, "rad, rad/s", "the upper end of the trials' perturbations")
    pulse: bool = setting(False, Flag(), "", "the scenario of a torque pulse on the plant")
    pulse_amplitude: float = setting(3.0, Real(), "N m", "the pulse's torque")
    pulse_duration: float = setting(0.2, POSITIVE, "s", "the pulse's length, from the start of the transition")
    mass_mismatch: float = setting(None, FRACTION, "", "the plant's masses and inertias larger by this fraction")
    stiffness_mismatch: float = setting(None, FRACTION, "", "the plant's stiffness k larger by this fraction")
    friction_mismatch: float = setting(None, FRACTION, "", "the plant's frictions f1, f2 larger by this fraction")
    measure: str = setting("full", Choice(MEASUREMENTS), "",
                           "what the controller sees: the whole state, or the positions th1, th2")
    noise: tuple = setting(None, Sigmas(SIGMA_MAX, _OVERFLOW), "rad, rad/s",
                           "the measurement noise's sigma: one number, or one per measured state")
    torque_noise: float = setting(0.0, Real(0.0, high=SIGMA_MAX, why=_OVERFLOW), "N m",
                                  "the sigma of a noise on the applied torque")
    estimator: str = setting("auto", Choice(ESTIMATORS), "",
                             "the Kalman filter: on, off, or auto (on with measure = positions or offset_free)")
    offset_free: bool = setting(False, Flag(), "", "estimate a constant input disturbance and cancel it")
    kf_noise: tuple = setting(None, Sigmas(SIGMA_MAX, _OVERFLOW), "rad, rad/s",
                              "the filter's measurement sigma(s) (default: noise, at least a floor)")
    kf_process: float = setting(1e-4, SIGMA, "rad/s", "the filter's process-noise sigma on each velocity a step")
    kf_disturbance: float = setting(1e-3, SIGMA, "N m", "the filter's random-walk sigma of the disturbance a step")

    def validate(self):
        measured = 4 if self.measure == "full" else 2
        for name in ("noise", "kf_noise"):
            value = getattr(self, name)
            if value is not None and len(value) not in (1, measured):
                raise InputError(f"{name} must be 1 or {measured} numbers for measure = {self.measure}, "
                                 f"got {value!r}")
        if self.estimator == "off" and (self.measure == "positions" or self.offset_free):
            raise InputError("estimator = off needs measure = full and no offset_free: the controller must see "
                             "the whole state")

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
class MPCSettings(_Weights, Settings):
    """Task 4's MPC: the LTV MPC (``kind = "ltv"``) or the non-linear MPC by real-time iteration."""

    Q: tuple = setting(None, Optional(WEIGHT), "", "the diagonal of the MPC's state weight (default: the parameter "
                                                   "set's, cost.TRACKING_WEIGHTS; Set 1: 200, 200, 1, 1)")
    R: float = setting(None, Optional(TORQUE_WEIGHT), "", "the MPC's torque weight (default: the set's; Set 1: 0.1)")
    QT: tuple = setting(None, Optional(WEIGHT), "", "only with terminal = Q: the terminal weight (default: Q)")
    horizon: int = setting(25, Integer(1), "steps", "the window's length (0.125 s at dt = 5 ms)")
    terminal: str = setting("cost-to-go", Choice(TERMINALS), "",
                            "the window's terminal weight: the TV-LQR's cost-to-go, Q (the report's code) or "
                            "the DARE's solution")
    u_min: float = setting(None, Optional(Real()), "N m", "the lower torque bound (default: Set 1's -1.5, scaled "
                                                          "with u_eq2)")
    u_max: float = setting(None, Optional(Real()), "N m", "the upper torque bound (default: Set 1's 15, scaled)")
    solver: str = setting(QP_SOLVERS[0], Choice(QP_SOLVERS), "",
                          "the window QP's solver: auto (the Riccati passes), riccati, or a CasADi conic plugin")
    kind: str = setting(KINDS[0], Choice(KINDS), "",
                        "ltv (the linear MPC on the error dynamics) or nonlinear (the real-time iteration)")
    sqp_iterations: int = setting(SQP_ITERATIONS, Integer(1), "",
                                  "nonlinear only: QPs a step at most (1: the real-time iteration)")

    @property
    def label(self):
        """The MPC's name in tables and titles: ``LTV MPC``, ``NMPC RTI`` (the real-time iteration) or
        ``NMPC SQP N`` (at most ``N`` QPs a step)."""
        if self.kind == "ltv":
            return "LTV MPC"
        return "NMPC RTI" if self.sqp_iterations == 1 else f"NMPC SQP {self.sqp_iterations}"


@dataclasses.dataclass(frozen=True)
class AnimationSettings(Settings):
    """Task 5's GIF."""

    source: str = setting("task3", Choice(SOURCES), "", "the closed loop replayed: task3 (TV-LQR) or task4 (MPC)")
    skip: int = setting(None, Optional(Integer(1)), "samples",
                        "every skip-th sample is a frame (default: the smallest giving real-time frames)")
    fps: float = setting(None, Optional(Real(GIF_MIN_FPS, high=GIF_MAX_FPS)), "1/s", "frames a second "
                                                                                     "(default: real time)")
    dpi: int = setting(80, Integer(10), "1/in", "the GIF's resolution")
    size: tuple = setting((5.0, 5.0), Vector(2, low=1.0), "in", "the GIF's width and height")
    torque_bar: bool = setting(False, Flag(), "", "draw a bar of the applied torque")

    def validate(self):
        pixels = self.size[0] * self.dpi * self.size[1] * self.dpi
        if not pixels <= GIF_MAX_PIXELS:
            largest = int(math.sqrt(GIF_MAX_PIXELS / (self.size[0] * self.size[1])))
            fix = (f"the largest dpi for this size is {largest}" if largest >= 10 else
                   "this size is too large at any dpi (at least 10)")
            raise InputError(f"size x dpi = {self.size[0]:g} x {self.size[1]:g} in at {self.dpi} dpi gives "
                             f"{pixels / 1e6:.3g} Mpx a frame, more than the {GIF_MAX_PIXELS / 1e6:g} Mpx a GIF "
                             f"frame may have; {fix}")


SECTIONS = {  # the tables of the configuration (and of a TOML file) and their classes
    "newton": NewtonSettings, "task1": Case, "task1_compare": Case, "task2": Case,
    "tracking": TrackingSettings, "mpc": MPCSettings, "animation": AnimationSettings,
}
