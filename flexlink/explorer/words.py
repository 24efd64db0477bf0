"""What the explorer says in words: each field's help, a status's reason, the bounds warning for a student.

``HELP`` gives every field what it is, its unit, what raising it does and the section of docs/model.md that
explains it (``help_text``, ``section``). ``tracking_reason`` is the command line's one line for a closed
loop's status (``cli.exit_status`` prints it; ``Metrics.lost_text`` is the library's), with the case that
the command line leaves implicit said too: a settle window that covers the whole run. ``bounds_sentence``
says ``loop.nominal.bounds_warning``'s facts as a sentence.
"""

import re

import numpy as np

MODEL_DOC = "docs/model.md"
# key -> (what it is, unit ("" when none), what raising it does, the heading of docs/model.md)
_OCP = "The optimal control problem (Tasks 1 and 2)"
_MPC = "LTV MPC (Task 4)"
_LQR = "TV-LQR tracking (Task 3)"
_EST = "Estimation and offset-free control"
_STATUS = "Statuses of a closed loop"
_PARAM = "Parameter sets"
HELP = {
    "set": ("the parameter set of the link (masses, lengths, inertias, frictions, stiffness)", "",
            "Sets 2 and 3 are heavier and longer links: a larger torque holds them up", _PARAM),
    "params.m1": ("the mass of link 1", "kg", "a heavier first link: more torque to lift it", _PARAM),
    "params.m2": ("the mass of link 2", "kg", "a heavier second link: more torque, a slower swing", _PARAM),
    "params.l1": ("the length of link 1", "m", "a longer arm and a larger gravity torque", _PARAM),
    "params.l2": ("the length of link 2", "m", "a longer second link, a slower elastic swing", _PARAM),
    "params.lc1": ("the distance from joint 1 to the centre of mass of link 1", "m",
                   "moves link 1's mass outwards: more gravity torque", _PARAM),
    "params.lc2": ("the distance from joint 2 to the centre of mass of link 2", "m",
                   "moves link 2's mass outwards", _PARAM),
    "params.I1": ("the inertia of link 1 about its centre of mass", "kg m²", "link 1 accelerates less for a torque",
                  _PARAM),
    "params.I2": ("the inertia of link 2 about its centre of mass", "kg m²", "link 2 swings more slowly", _PARAM),
    "params.f1": ("the viscous friction of joint 1", "N m s/rad", "damps the motion, costs torque", _PARAM),
    "params.f2": ("the viscous friction of joint 2", "N m s/rad", "damps the elastic swing of link 2", _PARAM),
    "params.k": ("the stiffness of the elastic joint", "N m/rad", "a stiffer joint: link 2 follows link 1 more "
                 "closely (each new value builds its model's kernels once)", _PARAM),
    "params.g": ("gravity", "m/s²", "more torque to hold the arm up", _PARAM),
    "dt": ("the sampling time of the discrete model", "s", "fewer samples and a coarser model; J is a sum over "
           "the samples, so it shrinks about as 1/dt", "State space and discretization"),
    "method": ("the discretization of the model: explicit Euler or Runge-Kutta 4", "", "rk4 is more accurate and "
               "slower", "State space and discretization"),
    "task2.reference": ("the reference of Task 2: the smooth trapezoidal-velocity path, or Task 1's step", "",
                        "", _OCP),
    "task2.T": ("the horizon of Task 2, the nominal of every tracker", "s", "more samples: a longer run, a larger "
                "sum J", _OCP),
    "task2.window": ("the transition window t_start,t_end of the smooth reference", "s",
                     "a later or longer transition; a shorter one needs more torque", _OCP),
    "task2.Q": ("the diagonal of Q: the weights of the state errors in Task 2's cost", "per rad², per (rad/s)²",
                "the optimum follows the reference more closely, with more torque", _OCP),
    "task2.R": ("the weight R of the torque error u - u_ref in Task 2's cost", "per (N m)²",
                "a smoother, smaller torque, and a looser tracking of the reference", _OCP),
    "task2.QT": ("the diagonal of the terminal weight QT on the last state error", "per rad², per (rad/s)²",
                 "the optimum ends closer to the final equilibrium", _OCP),
    "newton.hessian": ("Newton's Hessian: Gauss-Newton, or the exact Hessian of the Lagrangian", "",
                       "exact takes fewer iterations near the optimum", "Exact-Hessian option"),
    "newton.tol": ("Newton stops when the step ||du||_2 is at most tol", "N m", "fewer iterations, a less "
                   "accurate optimum", "Stopping and statuses"),
    "newton.max_iter": ("the most iterations Newton takes before it says max_iter", "", "", "Stopping and statuses"),
    "tracker": ("the closed loop shown and animated: the LTV MPC, the TV-LQR or the non-linear MPC", "", "",
                _STATUS),
    "mpc.sqp_iterations": ("the non-linear MPC's QPs per step at most (1: the real-time iteration)", "",
                           "each step converges further, and costs more", "Converged SQP (`--sqp-iterations N`)"),
    "mpc.horizon": ("the MPC's prediction horizon H", "steps of dt", "the MPC sees further ahead; a step with a "
                    "bound active costs more", "Window problem"),
    "mpc.terminal": ("the MPC's terminal weight: the cost-to-go, Q (the report's code) or the DARE solution", "", "",
                     "Terminal weight"),
    "mpc.u_min": ("the lower bound of the torque the MPC may apply", "N m", "a looser bound, active less often",
                  "Window problem"),
    "mpc.u_max": ("the upper bound of the torque the MPC may apply", "N m", "a looser bound, active less often",
                  "Window problem"),
    "mpc.solver": ("the solver of the MPC's window QP: auto (the Riccati passes), or a CasADi conic plugin", "", "",
                   "Fast path and the window's QP"),
    "mpc.Q": ("the diagonal of the MPC's state weight Q", "per rad², per (rad/s)²", "a stiffer correction of the "
              "error, with more torque", "Window problem"),
    "mpc.R": ("the MPC's torque weight R", "per (N m)²", "a gentler correction", "Window problem"),
    "mpc.QT": ("the diagonal of the MPC's terminal weight with terminal = Q", "per rad², per (rad/s)²", "",
               "Terminal weight"),
    "tracking.Q": ("the diagonal of the TV-LQR's state weight Q", "per rad², per (rad/s)²",
                   "a stiffer correction of the error, with more torque", _LQR),
    "tracking.R": ("the TV-LQR's torque weight R", "per (N m)²", "a gentler correction", _LQR),
    "tracking.QT": ("the diagonal of the TV-LQR's terminal weight", "per rad², per (rad/s)²", "", _LQR),
    "tracking.perturbation": ("the initial perturbation delta = x_0 - x_opt_0: report, random or four numbers",
                              "rad, rad, rad/s, rad/s", "a harder start; at 4 times the report's the LTV MPC is "
                              "lost", _LQR),
    "tracking.seed": ("the seed of the random perturbation, the trials and the noise", "", "", _LQR),
    "tracking.perturbation_high": ("the random perturbation and the trials draw delta from U[0, high]^4",
                                   "rad, rad/s", "harder trials", _LQR),
    "tracking.measure": ("what the controller measures: the whole state, or the positions only", "", "", _EST),
    "tracking.noise": ("the sigma of the measurement noise", "rad, rad/s", "a noisier loop", _EST),
    "tracking.torque_noise": ("the sigma of a noise on the applied torque", "N m", "a noisier loop", _EST),
    "tracking.mass_mismatch": ("the plant's masses and inertias are larger than the model's by this fraction", "",
                               "a worse model of the plant", _EST),
    "tracking.stiffness_mismatch": ("the plant's stiffness k is larger than the model's by this fraction", "",
                                    "a worse model of the plant", _EST),
    "tracking.friction_mismatch": ("the plant's frictions are larger than the model's by this fraction", "",
                                   "a worse model of the plant", _EST),
    "tracking.estimator": ("the Kalman filter on the error: on, off, or auto (on when it is needed)", "", "", _EST),
    "tracking.offset_free": ("estimate a constant torque disturbance and cancel it (integral action)", "", "",
                             _EST),
    "tracking.kf_noise": ("the filter's assumed measurement sigma", "rad, rad/s", "the filter trusts the "
                          "measurements less", _EST),
    "tracking.kf_process": ("the filter's process-noise sigma on each velocity per step", "rad/s",
                            "the filter follows the measurements faster, and noisier", _EST),
    "tracking.kf_disturbance": ("the filter's random-walk sigma of the disturbance per step", "N m",
                                "the disturbance estimate moves faster", _EST),
    "tracking.settle_tol": ("settled: the largest |e| over the settle window is at most this", "rad, rad/s",
                            "a looser test: more loops count as settled", _STATUS),
    "tracking.settle_window": ("the last seconds of the run that the settle test looks at", "s",
                               "a stricter test; a window longer than T leaves no time to settle", _STATUS),
    "tracking.trials": ("robustness: this many closed loops from seeded perturbations U[0, high]^4", "",
                        "a better estimate of the success rate, and a longer run", _STATUS),
    "tracking.pulse": ("scenario: a torque pulse on the plant at the start of the transition", "", "", _STATUS),
    "tracking.pulse_amplitude": ("the torque of the pulse", "N m", "a harder disturbance", _STATUS),
    "tracking.pulse_duration": ("the length of the pulse", "s", "a harder disturbance", _STATUS),
    "task1.T": ("the horizon of Task 1's main case (step reference)", "s", "", _OCP),
    "task1_compare.T": ("the horizon of Task 1's comparison case", "s", "", _OCP),
    "task1.Q": ("the diagonal of Q of Task 1's main case", "per rad², per (rad/s)²",
                "the optimum follows the step more closely", _OCP),
    "task1.R": ("R of Task 1's main case", "per (N m)²", "a smoother torque", _OCP),
    "task1.QT": ("the diagonal of QT of Task 1's main case", "per rad², per (rad/s)²", "", _OCP),
}


def anchor(heading):
    """The id of a heading of a Markdown page, as GitHub makes it (lower case, spaces to dashes)."""
    text = re.sub(r"[^\w\- ]", "", heading.strip().lower())
    return text.replace(" ", "-")


def help_text(key):
    """One paragraph of the field ``key``'s help: what it is, its unit, what raising it does."""
    what, unit, raising, _ = HELP[key]
    text = what[0].upper() + what[1:] + (f" [{unit}]" if unit else "") + "."
    return text + (f" Raising it: {raising}." if raising else "")


def section(key):
    """``(heading, anchor)`` of the section of docs/model.md that explains ``key``."""
    heading = HELP[key][3]
    return heading, anchor(heading)


def tracking_reason(m, settle_tol, T):
    """The one line that says why a closed loop's ``Metrics`` ``m`` did not settle ("" when it settled): the
    command line's (``cli.exit_status``), and that a settle window covering the whole run left no time."""
    if m.status == "settled":
        return ""
    if m.status == "diverged":
        return f"the closed loop {m.line()}"
    if m.status == "lost":
        return m.lost_text()
    text = (f"largest error over the last {m.window_s:g} s {m.last_window_error:.1e} > {settle_tol:g} "
            f"(slow, or an offset)")
    if m.window_s >= T:
        text += f"; the {m.window_s:g} s settle window covers the whole run of T = {T:g} s"
    return text


def bounds_sentence(nominal, u_min, u_max, u_end):
    """``loop.nominal.bounds_warning``'s facts in a sentence: where the optimum needs a torque outside the
    MPC's bounds, how much and for how long; ``None`` when it never does."""
    u = np.append(nominal.u, u_end)
    outside = np.flatnonzero((u < u_min) | (u > u_max))
    if len(outside) == 0:
        return None
    k = int(outside[0])
    side = "above the upper" if u[k] > u_max else "below the lower"
    when = f"at t = {k * nominal.dt:.2f} s (step {k})" if k < nominal.steps else "to hold the final equilibrium"
    return (f"The optimal trajectory needs {u[k]:.4g} N m {when}, {side} bound of the MPC's [{u_min:g}, "
            f"{u_max:g}] N m, during {len(outside)} steps ({len(outside) * nominal.dt:.3g} s): there the MPC "
            f"cannot apply the optimum's torque, and its loop leaves the optimum.")
