"""Reference trajectories between the two equilibria (docs/model.md, "The optimal control problem").

Both generators return ``x_ref (N, 4)`` and ``u_ref (N,)`` sampled at
``t_k = k dt``, ``k = 0 .. N-1``, ``N = round(T / dt)``.

- ``step_reference``: ``(x_eq1, u_eq1)`` for ``k < N/2``, ``(x_eq2, u_eq2)`` after.
- ``smooth_reference``: rest at eq1, a trapezoidal-velocity transition on
  ``[t_start, t_end]``, rest at eq2.
"""

import math

import numpy as np

from dynamics import DT, PARAMETER_SETS, check_dt
from equilibrium import equilibria
from flexlink.base.errors import InputError

REFERENCES = ("step", "smooth")  # Task 1's and Task 2's
T_DEFAULT = 30.5  # horizon of Tasks 1 and 2 [s]
TRANSITION = (13.0, 17.5)  # the report's transition window of the smooth reference, on T_DEFAULT [s]


def horizon_samples(T, dt=DT):
    """``N = round(T / dt)``; raises ``InputError`` for a horizon under two samples."""
    dt = check_dt(dt)
    if isinstance(T, bool) or not isinstance(T, (int, float, np.floating, np.integer)) or not math.isfinite(T):
        raise InputError(f"T must be a finite number of seconds, got {T!r}")
    N = round(T / dt)
    if N < 2:
        raise InputError(f"T must hold at least two samples of dt = {dt}, got T = {T!r}")
    return N


def trapezoidal_profile(tau):
    """Normalized trapezoidal-velocity path ``s(tau)`` and its rate ``ds/dtau``.

    ``tau`` in ``[0, 1]`` (clipped outside): constant acceleration on the first
    third, constant velocity ``3/2`` on the middle third, constant deceleration
    on the last third; ``s(0) = 0``, ``s(1) = 1``, ``s`` and ``ds/dtau``
    continuous.
    """
    tau = np.clip(np.asarray(tau, dtype=float), 0.0, 1.0)
    v_max = 1.5  # the area under the trapezoid, (2/3) v_max, is 1
    accel = v_max / (1 / 3)
    s = np.where(
        tau < 1 / 3,
        0.5 * accel * tau**2,
        np.where(tau <= 2 / 3, 0.25 + v_max * (tau - 1 / 3), 1.0 - 0.5 * accel * (1.0 - tau) ** 2),
    )
    ds = np.where(tau < 1 / 3, accel * tau, np.where(tau <= 2 / 3, v_max, accel * (1.0 - tau)))
    return s, ds


def step_reference(T=T_DEFAULT, dt=DT, params=PARAMETER_SETS[1]):
    """Step from eq1 to eq2 at ``k = N/2``. Returns ``(x_ref (N, 4), u_ref (N,))``."""
    N = horizon_samples(T, dt)
    (x1, u1), (x2, u2) = equilibria(params)
    after = np.arange(N) >= N / 2
    x_ref = np.where(after[:, None], x2, x1)
    u_ref = np.where(after, u2, u1)
    return x_ref, u_ref


def smooth_reference(T=T_DEFAULT, dt=DT, params=PARAMETER_SETS[1], t_start=TRANSITION[0], t_end=TRANSITION[1]):
    """Trapezoidal-velocity transition from eq1 to eq2 on ``[t_start, t_end]`` [s].

    ``q_ref = q1 + s (q2 - q1)``, ``qd_ref = ds/dt (q2 - q1)``, ``u_ref = u1 +
    s (u2 - u1)``. Returns ``(x_ref (N, 4), u_ref (N,))``. Raises
    ``InputError`` when the window is empty or not inside ``[0, T]``.
    """
    N = horizon_samples(T, dt)
    t_final = (N - 1) * dt
    if not (math.isfinite(t_start) and math.isfinite(t_end)) or not 0 <= t_start < t_end <= t_final:
        raise InputError(
            f"transition window [t_start, t_end] = [{t_start!r}, {t_end!r}] s must satisfy "
            f"0 <= t_start < t_end <= {t_final:g} s (the horizon)"
        )
    (x1, u1), (x2, u2) = equilibria(params)
    t = np.arange(N) * dt
    duration = t_end - t_start
    s, ds_dtau = trapezoidal_profile((t - t_start) / duration)
    dq = x2[:2] - x1[:2]
    x_ref = np.empty((N, 4))
    x_ref[:, :2] = x1[:2] + s[:, None] * dq
    x_ref[:, 2:] = (ds_dtau / duration)[:, None] * dq
    u_ref = u1 + s * (u2 - u1)
    return x_ref, u_ref
