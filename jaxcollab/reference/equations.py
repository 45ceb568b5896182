"""The paper's equations one by one, scalars and small NumPy arrays in float64:
Eq. (8)-(10) (interpolation, damping, DLS), the log map of Eq. (17), Eq. (21)'s state
machine for one (constraint, direction), and the velocity scaling of docs/method.md."""

import numpy as np


def interpolate(c, x_lo, x_hi, y_lo, y_hi):
    """Eq. (10): y_lo below x_lo, y_hi above x_hi, quintic in between."""
    if c <= x_lo:
        return float(y_lo)
    if c >= x_hi:
        return float(y_hi)
    t = (c - x_lo) / (x_hi - x_lo)
    return float(y_lo + (y_hi - y_lo) * (10 * t**3 - 15 * t**4 + 6 * t**5))


def damping_factor(sigma_m, eps, lambda_max):
    """Eq. (9): lambda^2 from the smallest singular value."""
    if sigma_m >= eps:
        return 0.0
    return (1.0 - (sigma_m / eps) ** 2) * lambda_max**2


def dls(J, lambda2, v):
    """Eq. (8) applied to a twist: T(q) v = J^T (J J^T + lambda^2 I)^-1 v."""
    n_rows, n_joints = J.shape
    if n_joints >= n_rows:
        return J.T @ np.linalg.solve(J @ J.T + lambda2 * np.eye(n_rows), v)
    # Tall J (j < 6): J J^T is singular; the same operator is (J^T J + l2 I)^-1 J^T.
    return np.linalg.solve(J.T @ J + lambda2 * np.eye(n_joints), J.T @ v)


def rotation_vector(R):
    """Log map of SO(3): axis * angle with angle in [0, pi], via a quaternion."""
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    if tr > 0:
        s = 2.0 * np.sqrt(tr + 1.0)
        w, x, y, z = (
            s / 4,
            (R[2, 1] - R[1, 2]) / s,
            (R[0, 2] - R[2, 0]) / s,
            (R[1, 0] - R[0, 1]) / s,
        )
    elif R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        s = 2.0 * np.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])
        w, x, y, z = (
            (R[2, 1] - R[1, 2]) / s,
            s / 4,
            (R[0, 1] + R[1, 0]) / s,
            (R[0, 2] + R[2, 0]) / s,
        )
    elif R[1, 1] > R[2, 2]:
        s = 2.0 * np.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2])
        w, x, y, z = (
            (R[0, 2] - R[2, 0]) / s,
            (R[0, 1] + R[1, 0]) / s,
            s / 4,
            (R[1, 2] + R[2, 1]) / s,
        )
    else:
        s = 2.0 * np.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1])
        w, x, y, z = (
            (R[1, 0] - R[0, 1]) / s,
            (R[0, 2] + R[2, 0]) / s,
            (R[1, 2] + R[2, 1]) / s,
            s / 4,
        )
    if w < 0:  # the half-sphere w >= 0 gives angle <= pi
        w, x, y, z = -w, -x, -y, -z
    v = np.array([x, y, z])
    n = np.linalg.norm(v)
    if n == 0.0:
        return np.zeros(3)
    return v * (2.0 * np.arctan2(n, w) / n)


def deactivation_update(state, a_r, a_v, t, T_deact, ts=1e-3, a_last=None, order=None, confirm=1):
    """Eq. (21) for one (constraint, direction).
    state = (t_start, t_end, a_start, n_lead, n_lag).

    Running while t <= t_end (the paper returns a_r once t > t_end; "<=" to half a
    sample, as t sits on the sample grid). A cancelled or idle ramp has t_end = t_start.
    a_last given: a new ramp starts from it instead of a_r (the "last" extension).
    order = (o_r, o_v) given: compare these instead of (a_r, a_v) (they equal the values
    except where a constraint is saturated at 0, where they measure how deep).
    confirm (the confirmation extension): n_lead counts the samples where the virtual
    arm leads (o_v > o_r) less those where it lags, never below 0; idle, the ramp starts
    when it reaches `confirm`. Running, n_lag counts lags less leads and cancels the
    ramp at `confirm`, and n_lead stops one short of it, so that a ramp that ends while
    the virtual arm leads is followed at once by the next. Each restarts from 0 when it
    acts; n_lag is 0 while idle. confirm = 1 is the paper's rule. Differences below
    64 float32 ulps relative (``max(|o_v|, |o_r|)``) are ties, in every precision
    (docs/method.md §7: the resolution chosen for round-off).
    """
    t_start, t_end, a_start, n_lead, n_lag = state
    o_r, o_v = (a_r, a_v) if order is None else order
    margin = 64 * float(np.finfo(np.float32).eps) * max(abs(o_v), abs(o_r))
    step = 1 if o_v > o_r + margin else (-1 if o_v < o_r - margin else 0)  # +1: leads away
    n_lead = max(n_lead + step, 0)
    if t_end > t_start and t <= t_end + 0.5 * ts:  # ramp running
        n_lead, n_lag = min(n_lead, confirm - 1), max(n_lag - step, 0)
        if n_lag >= confirm:  # cancelled: the virtual arm goes back toward the constraint
            t_end, n_lead, n_lag = t_start, 0, 0
            a = a_r
        else:
            a = interpolate(t, t_start, t_end, a_start, 1.0)
    else:
        n_lag = 0
        if n_lead >= confirm:  # trigger: the full twist moves away from the constraint
            t_start, t_end, n_lead = t, t + T_deact, 0
            a_start = a_r if a_last is None else a_last
            a = a_start
        else:
            a = a_r
    return a, (t_start, t_end, a_start, n_lead, n_lag)


def velocity_scale(v, v_max):
    """Largest uniform factor <= 1 keeping every |v_i| <= v_max_i (1 if v is zero)."""
    scale = 1.0
    for vi, vmax in zip(v, v_max):
        if abs(vi) > 0.0:
            scale = min(scale, vmax / abs(vi))
    return scale


def base_velocity_scale(xdot_base, base_max):
    """Uniform factor <= 1 for the base twist (vx, vy, wz): the planar speed against the
    smaller of the x and y limits (they act along the world axes, so any heading
    must respect both), and |wz| against its own limit."""
    vx, vy, wz = xdot_base
    return velocity_scale([np.hypot(vx, vy), wz], [min(base_max[0], base_max[1]), base_max[2]])
