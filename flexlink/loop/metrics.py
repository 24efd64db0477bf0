"""How well a closed loop tracks the nominal, and its status (docs/model.md, "Statuses").

Errors are ``e_t = x_t - x_opt_t`` ``(N, 4)``; their norms are infinity
norms over the state [rad, rad/s]. Statuses of a closed loop:

- ``diverged``: the state becomes non-finite, or ``|e_t|`` exceeds
  ``divergence_bound(e_0) = max(pi, 10 |e_0|)`` (ten times the initial error,
  and at least half a turn). The simulation of that loop stops there.
- ``lost``: ``max |e_t|`` over the last ``settle_window`` seconds is above
  ``settle_tol`` and at least ``LOST_FRACTION`` (half) of ``|e_0|``, and so is
  the final ``|e_{N-1}|``: the loop never came back to the trajectory, whether
  it came to rest elsewhere or keeps moving. The final error keeps a loop
  that is still coming back at the end from counting as lost (on a short
  horizon the last window holds the end of the transition, whose errors are
  large for a while). A loop that starts on the trajectory (``e_0 = 0``, the
  disturbance scenarios) is never lost: there is nothing to come back from;
  nor is one whose run is no longer than the window (it had no time to).
- ``not_settled``: ``max |e_t|`` over the last ``settle_window`` seconds is
  above ``settle_tol`` (default 1e-3 over 5 s) but below half of ``|e_0|``:
  the loop came back, slowly (or with an offset) for this tuning.
- ``settled`` otherwise.

The scripts exit 1 for ``diverged`` and ``lost`` and 0 for the others (``cli.exit_status``).
"""

import math
from typing import NamedTuple

import numpy as np

STATUSES = ("settled", "not_settled", "lost", "diverged")
FAILED = ("lost", "diverged")  # the statuses of a loop that failed (exit 1)
SETTLE_TOL = 1e-3  # "settled": the largest |e| over the last SETTLE_WINDOW seconds below this [rad, rad/s]
SETTLE_WINDOW = 5.0  # [s]
SETTLING_FRACTION = 0.02  # settling time: from when |e_t| stays below 2 % of its largest value
DIVERGENCE_FACTOR = 10.0  # diverged: |e_t| above this many times |e_0| ...
DIVERGENCE_FLOOR = math.pi  # ... and above half a turn [rad]
LOST_FRACTION = 0.5  # lost: the largest |e| over the last window is at least this fraction of |e_0|


def divergence_bound(e0_norm):
    """``max(pi, 10 |e_0|)``: an error norm past this means the loop diverged."""
    return max(DIVERGENCE_FLOOR, DIVERGENCE_FACTOR * float(e0_norm))


class Metrics(NamedTuple):
    """Tracking quality of one closed loop. Errors are infinity norms over the state [rad, rad/s]."""

    status: str  # one of STATUSES
    max_error: float  # max_t |e_t| (up to the divergence)
    final_error: float  # |e_{N-1}| (inf when diverged)
    last_window_error: float  # max |e_t| over the last settle_window seconds (inf when diverged)
    settling_time: float  # [s] from which |e_t| <= SETTLING_FRACTION max |e|; nan when not settled
    bound_violation: float  # [N m] max(u - u_max, u_min - u, 0) of the commanded torque; nan without bounds
    diverged_at_s: float  # [s] when the loop diverged; nan otherwise
    rms_last_window: float = math.nan  # RMS of |e_t|_2 over the last settle_window seconds
    estimator_rms: float = math.nan  # RMS of |e_hat_t - e_t|_2 over the same window; nan without estimator
    window_s: float = SETTLE_WINDOW  # the settle window [s]
    initial_error: float = math.nan  # |e_0|

    def lost_text(self):
        """Why the loop is lost, in one line."""
        return (f"the error over the last {self.window_s:g} s ({self.last_window_error:.2g}) is not below half "
                f"the initial error ({self.initial_error:.3g})")

    def line(self, bounds_name="violation"):
        """One line of the metrics; what does not apply is said in words."""
        if self.status == "diverged":
            return (f"DIVERGED at t = {self.diverged_at_s:.3f} s (max |e| = {self.max_error:.4g} before it)")
        settling = "not settled" if math.isnan(self.settling_time) else f"settling {self.settling_time:.2f} s"
        text = (f"max |e| {self.max_error:.3g}, final {self.final_error:.1e}, "
                f"last {self.window_s:g} s {self.last_window_error:.1e}")
        text += ", lost" if self.status == "lost" else f", {settling}"
        if not math.isnan(self.bound_violation):
            text += f", {bounds_name} {self.bound_violation:.3g} N m"
        return text

    def noise_line(self):
        """The RMS errors, for runs with noise or an estimator."""
        text = f"RMS |e| over the last {self.window_s:g} s {self.rms_last_window:.2e}"
        if not math.isnan(self.estimator_rms):
            text += f", estimator RMS error {self.estimator_rms:.2e}"
        return text


def inf_norms(d):
    """``max_i |d_i|`` over the last axis (the 4 states) of ``d`` (NaN where a state is NaN), by columns:
    the same numbers as ``np.abs(d).max(axis=-1)``, several times faster for a batch of loops."""
    d = np.abs(d)
    return np.maximum(np.maximum(d[..., 0], d[..., 1]), np.maximum(d[..., 2], d[..., 3]))


def error_norms(nominal, closed):
    """``|e_t|_inf`` ``(N,)`` (or ``(n, N)`` for a batch)."""
    return inf_norms(closed.x - nominal.x)


def _violation(closed, u_min, u_max):
    """The largest bound violation [N m] of the commanded torque; nan for a controller without bounds."""
    if u_min is None:
        return math.nan
    u = closed.commanded
    u = u[np.isfinite(u)]
    return max(0.0, float(np.max(u - u_max, initial=0.0)), float(np.max(u_min - u, initial=0.0)))


def metrics(nominal, closed, u_min=None, u_max=None, settle_tol=SETTLE_TOL, settle_window=SETTLE_WINDOW, e=None):
    """``Metrics`` of one closed loop against the nominal; bounds only for a controller that has them.
    ``e``: its ``error_norms`` when the caller has them (a batch's, computed at once)."""
    e = error_norms(nominal, closed) if e is None else e
    t = nominal.t
    diverged_at = int(closed.diverged_at)
    violation = _violation(closed, u_min, u_max)
    if diverged_at >= 0:
        before = e[:diverged_at]
        return Metrics("diverged", float(before.max()) if len(before) else math.inf, math.inf, math.inf, math.nan,
                       violation, float(t[diverged_at]), window_s=settle_window, initial_error=float(e[0]))
    window = t >= t[-1] - settle_window
    last = float(e[window].max())
    err = closed.x - nominal.x
    rms = float(np.sqrt(np.mean(np.sum(err[window] ** 2, axis=1))))
    est = math.nan
    if closed.e_hat is not None:
        miss = closed.e_hat - err[:-1]
        est = float(np.sqrt(np.mean(np.sum(miss[window[:-1]] ** 2, axis=1))))
    above = np.nonzero(e > SETTLING_FRACTION * e.max())[0]
    status = status_of(last, float(e[0]) if not window[0] else 0.0, settle_tol, float(e[-1]))
    if status != "settled":
        settling = math.nan
    else:
        settling = 0.0 if len(above) == 0 else float(t[min(above[-1] + 1, len(t) - 1)])
    return Metrics(status, float(e.max()), float(e[-1]), last, settling, violation, math.nan, rms, est, settle_window,
                   float(e[0]))


def status_of(last_window_error, initial_error, settle_tol=SETTLE_TOL, final_error=None):
    """The status of a loop that did not diverge, from its largest error over the last window, ``|e_0|`` and
    its final error (default: the last window's; the module docstring)."""
    if last_window_error <= settle_tol:
        return "settled"
    final = last_window_error if final_error is None else final_error
    if initial_error > 0 and min(last_window_error, final) >= LOST_FRACTION * initial_error:
        return "lost"
    return "not_settled"
