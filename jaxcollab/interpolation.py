"""Smooth saturating interpolation, Eq. (10)."""

import jax.numpy as jnp


def quintic(c, x_lo, x_hi, y_lo, y_hi):
    r"""Map ``c`` from ``[x_lo, x_hi]`` to ``[y_lo, y_hi]`` with a quintic, Eq. (10).

    .. math:: f = y^- + (y^+ - y^-)(10 t^3 - 15 t^4 + 6 t^5),\quad
              t = \mathrm{clip}((c - x^-)/(x^+ - x^-), 0, 1)

    Constant outside the interval; first and second derivatives vanish at both ends,
    so the output is C2, monotone and stays in ``[min(y-, y+), max(y-, y+)]``.
    ``y_lo > y_hi`` gives a decreasing map (Eq. 17). The gradient with respect to
    every argument is zero outside ``(x_lo, x_hi)``. The polynomial is evaluated as
    ``t^3 (10 - 15 t + 6 t^2)`` so small outputs keep their relative precision (the
    deactivation test of Eq. 21 compares such values).

    Requires ``x_lo < x_hi`` (checked by ``ControllerParams.validate``, not here).
    Finite for any finite ``c``; infinite ``c`` saturates.
    """
    t = jnp.clip((c - x_lo) / (x_hi - x_lo), 0, 1)
    y = y_lo + (y_hi - y_lo) * (t**3 * (10 + t * (6 * t - 15)))
    # Round-off can overshoot the ends by an ulp (float32); the bounds are a contract.
    return jnp.clip(y, jnp.minimum(y_lo, y_hi), jnp.maximum(y_lo, y_hi))
