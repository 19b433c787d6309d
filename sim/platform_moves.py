"""Step trains of whole platform moves, for the board model's fast path.

The motion controller (:mod:`hdl.motion`) ramps its step rate linearly from ``v_approach`` to
``v_max`` and back, mirroring the ramp; :func:`move_step_ticks` gives the ticks of the ``n`` step
edges of such a trapezoidal (or triangular) profile in closed form, as a continuous-time
approximation of the NCO (used where the board model does not step the controller exactly).
"""

import math

import numpy as np

__all__ = ["move_step_ticks"]


def move_step_ticks(n, *, v_max, v_approach, accel, accel_frac=16, start=0, spacing=1):
    """Ticks of ``n`` step edges from ``start``: rates in the controller's register units
    (steps per tick x 2^32; ``accel`` steps per tick^2 x 2^(32 + accel_frac)), edges at least
    ``spacing`` ticks apart."""
    if n <= 0:
        return np.zeros(0, dtype=np.int64)
    v0 = max(v_approach, 1) / 2.0**32
    v1 = max(v_max, v_approach, 1) / 2.0**32
    a = accel / 2.0**(32 + accel_frac)
    k = np.arange(1, n + 1, dtype=np.float64)
    if a <= 0 or v1 <= v0:
        t = k / v0
    else:
        d_ramp = (v1 * v1 - v0 * v0) / (2 * a)          # steps to reach v_max
        if 2 * d_ramp > n:                               # triangular
            d_ramp = n / 2.0
            v1 = math.sqrt(v0 * v0 + 2 * a * d_ramp)
        t_ramp = (v1 - v0) / a
        t_cruise = (n - 2 * d_ramp) / v1
        total = 2 * t_ramp + t_cruise

        def t_accel(x):
            return (np.sqrt(v0 * v0 + 2 * a * x) - v0) / a

        t = np.where(k <= d_ramp, t_accel(np.minimum(k, d_ramp)),
                     np.where(k <= n - d_ramp, t_ramp + (k - d_ramp) / v1,
                              total - t_accel(np.maximum(n - k, 0.0))))
    ticks = start + np.ceil(t).astype(np.int64)
    gaps = np.maximum(np.diff(ticks, prepend=start - spacing), spacing)
    return start - spacing + np.cumsum(gaps)
