# ruff: noqa: E501, E731  (one equation per line reads like the paper)
"""Plain NumPy float64 oracle of Navarro et al., IROS 2017, Eqs. (1)-(22).

Written from the paper and docs/method.md only (it never imports jaxcollab), with loops
and ifs so that it reads like the paper. Kinematics come from C MuJoCo, closest points
from coal (GJK), so neither depends on the code under test.
"""

import math

import coal
import mujoco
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
    acts; n_lag is 0 while idle. confirm = 1 is the paper's rule.
    """
    t_start, t_end, a_start, n_lead, n_lag = state
    o_r, o_v = (a_r, a_v) if order is None else order
    step = 1 if o_v > o_r else (-1 if o_v < o_r else 0)  # +1: leads away from the constraint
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


def object_in_base(obj, R_WB, p_WB):
    """The object's geometry in B; world objects are mapped by T_BW = T_WB^-1."""
    obj = {
        k: (np.asarray(v, dtype=float) if k not in ("type", "frame") else v) for k, v in obj.items()
    }
    if obj["frame"] == "base":
        return obj
    assert obj["frame"] == "world", obj["frame"]
    to_B = lambda x: R_WB.T @ (x - p_WB)
    out = dict(obj, frame="base")
    if obj["type"] in ("sphere", "box"):
        out["center"] = to_B(obj["center"])
    if obj["type"] == "box":
        out["R"] = R_WB.T @ obj.get("R", np.eye(3))
    if obj["type"] == "halfspace":  # n.x_W <= off  <=>  (R^T n).x_B <= off - n.p_WB
        out["normal"] = R_WB.T @ obj["normal"]
        out["offset"] = float(obj["offset"] - obj["normal"] @ p_WB)
    if obj["type"] == "capsule":
        out["p0"], out["p1"] = to_B(obj["p0"]), to_B(obj["p1"])
    return out


def coal_shape(obj):
    """coal geometry and its placement in B for an object already expressed in B."""
    R, p = np.eye(3), np.zeros(3)
    if obj["type"] == "sphere":
        shape, p = coal.Sphere(float(obj["radius"])), obj["center"]
    elif obj["type"] == "box":  # coal.Box takes full side lengths
        shape, R, p = coal.Box(*(2.0 * obj["half_size"])), obj.get("R", np.eye(3)), obj["center"]
    elif obj["type"] == "halfspace":  # solid: {x : normal . x <= offset}
        n = obj["normal"] / np.linalg.norm(obj["normal"])
        shape = coal.Halfspace(n, float(obj["offset"]) / np.linalg.norm(obj["normal"]))
    elif obj["type"] == "capsule":  # coal.Capsule(radius, length): segment along local z
        axis = obj["p1"] - obj["p0"]
        length = np.linalg.norm(axis)
        p = 0.5 * (obj["p0"] + obj["p1"])
        if length == 0.0:
            return coal.Sphere(float(obj["radius"])), R, p
        z = axis / length
        x = np.cross(z, [1.0, 0.0, 0.0] if abs(z[0]) < 0.9 else [0.0, 1.0, 0.0])
        x /= np.linalg.norm(x)
        R = np.column_stack([x, np.cross(z, x), z])
        shape = coal.Capsule(float(obj["radius"]), float(length))
    else:
        raise ValueError(f"unknown object type {obj['type']!r}")
    return shape, np.asarray(R, dtype=float), np.asarray(p, dtype=float)


def sphere_object_distance(center, radius, obj_B):
    """GJK (coal): signed distance, p_obj, p_sphere and the penetration direction n."""
    shape, R, p = coal_shape(obj_B)
    req, res = coal.DistanceRequest(True, 0.0, 0.0), coal.DistanceResult()
    dist = coal.distance(
        coal.Sphere(float(radius)),
        coal.Transform3s(np.eye(3), np.asarray(center, dtype=float)),
        shape,
        coal.Transform3s(R, p),
        req,
        res,
    )
    p_sphere = np.array(res.getNearestPoint1())  # object 1 is the sphere
    p_obj = np.array(res.getNearestPoint2())
    # Direction centre -> object: outside, p_obj is the surface point nearest the centre;
    # inside, coal's p_obj is the nearest surface point (checked in the self-test).
    # With the centre exactly on the surface, fall back on coal's normal (sign irrelevant).
    to_obj = p_obj - center
    n = to_obj / np.linalg.norm(to_obj) if np.linalg.norm(to_obj) > 1e-12 else np.array(res.normal)
    return float(dist), p_obj, p_sphere, n


class ReferenceController:
    """One controller sample per step(): Eqs. (1)-(22) with the resolutions of docs/method.md."""

    def __init__(
        self,
        mjcf,
        *,
        params,
        constraints=("singularity", "manipulability", "distance", "angular"),
        tcp_site="tcp",
        arm_joints,
        base_joints=("base_x", "base_y", "base_yaw"),
        merge="product",
        axis_distance="paper",
        axis_tol=1e-9,
        ts=1e-3,
        compensate_base_rotation=False,
        limit_velocities=True,
        deactivation=True,
        deactivation_start="real",
        deactivation_confirm=0.05,  # jc.ControllerConfig's default [s]; 0: the paper's rule
        joint_limit_decel=5.0,  # jc.ControllerConfig's default; None: no joint-limit clip
        objects=(),
        q0,
        R_ref=None,
    ):
        if str(mjcf).lstrip().startswith("<"):  # an XML string, else a path
            self.model = mujoco.MjModel.from_xml_string(mjcf)
        else:
            self.model = mujoco.MjModel.from_xml_path(str(mjcf))
        self.data = mujoco.MjData(self.model)
        self.p = {
            k: (np.asarray(v, dtype=float) if np.ndim(v) else float(v)) for k, v in params.items()
        }
        needed = {"B", "eps", "lambda_max"} | ({"T_deact"} if deactivation else set())
        needed |= {"radius", "d_min", "d_th"} if ("distance" in constraints or objects) else set()
        needed |= {"m_min", "m_th", "alpha"} if "manipulability" in constraints else set()
        needed |= {"dtheta_th", "dtheta_max"} if "angular" in constraints else set()
        assert needed <= set(self.p), f"missing params {sorted(needed - set(self.p))}"
        self.constraints, self.merge, self.axis_distance = tuple(constraints), merge, axis_distance
        assert merge in ("product", "min") and axis_distance in ("paper", "ray"), (
            merge,
            axis_distance,
        )
        self.axis_tol, self.ts = axis_tol, ts
        self.compensate = compensate_base_rotation
        self.limit_velocities, self.deactivation = limit_velocities, deactivation
        assert deactivation_start in ("real", "last"), deactivation_start
        self.deactivation_start = deactivation_start
        # samples the comparison must hold for, at least one (one: the paper's rule)
        self.confirm = max(1, int(round(deactivation_confirm / ts)))
        self.joint_limit_decel = joint_limit_decel
        self.objects = [dict(o) for o in objects]
        m = self.model
        self.site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, tcp_site)
        assert self.site >= 0, f"no site {tcp_site!r}"
        self.arm = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n) for n in arm_joints]
        self.base = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n) for n in base_joints]
        assert min(self.arm + self.base + [0]) >= 0, "unknown joint name"
        self.j = len(self.arm)
        self.base_body = m.jnt_bodyid[self.base[-1]] if self.base else 0  # body 0: world
        self.q_lim = [tuple(m.jnt_range[i]) if m.jnt_limited[i] else None for i in self.arm]
        self.qdot_max = np.array([self._velocity_limit(i) for i in self.arm])
        self.base_max = np.array(
            [self._velocity_limit(i) for i in self.base] if self.base else [np.inf] * 3
        )
        q0 = np.asarray(q0, dtype=float)
        if R_ref is None:  # R in B does not depend on the base pose
            R_ref = self._kinematics(q0, (0.0, 0.0, 0.0))[1]
        self.R_ref = np.asarray(R_ref, dtype=float)
        k = len(self.constraints)
        self.n = 0  # samples so far: t = n * ts, as an integer count (no drift)
        self.t_start, self.t_end, self.a_start = np.zeros((k, 6)), np.zeros((k, 6)), np.ones((k, 6))
        self.n_lead, self.n_lag = np.zeros((k, 6), int), np.zeros((k, 6), int)
        self.a_last = np.ones((k, 6))  # previous output, for deactivation_start="last"

    def _velocity_limit(self, joint):
        """min(|lo|, |hi|) of the ctrlrange of a <velocity> actuator on that joint, else inf."""
        m, limit = self.model, np.inf
        for a in range(m.nu):
            is_velocity = (
                m.actuator_gaintype[a] == mujoco.mjtGain.mjGAIN_FIXED
                and m.actuator_biastype[a] == mujoco.mjtBias.mjBIAS_AFFINE
                and m.actuator_biasprm[a, 1] == 0.0
                and m.actuator_biasprm[a, 2] < 0.0
            )
            if (
                m.actuator_trntype[a] == mujoco.mjtTrn.mjTRN_JOINT
                and m.actuator_trnid[a, 0] == joint
                and m.actuator_ctrllimited[a]
                and is_velocity
            ):
                lo, hi = m.actuator_ctrlrange[a]
                limit = min(limit, abs(lo), abs(hi))
        return limit

    def _kinematics(self, q, base_pose):
        """Section 1 of the brief: TCP p, R and the 6 x j Jacobian in B; B's world pose."""
        m, d = self.model, self.data
        d.qpos[:] = m.qpos0  # joints that are neither arm nor base stay at qpos0
        for i, qi in zip(self.arm, q):
            d.qpos[m.jnt_qposadr[i]] = qi
        for i, bi in zip(self.base, base_pose):
            d.qpos[m.jnt_qposadr[i]] = bi
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        jacp, jacr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
        mujoco.mj_jacSite(m, d, jacp, jacr, self.site)
        R_WB = d.xmat[self.base_body].reshape(3, 3).copy()
        p_WB = d.xpos[self.base_body].copy()
        p = R_WB.T @ (d.site_xpos[self.site] - p_WB)
        R = R_WB.T @ d.site_xmat[self.site].reshape(3, 3)
        cols = [m.jnt_dofadr[i] for i in self.arm]
        J = np.vstack([R_WB.T @ jacp[:, cols], R_WB.T @ jacr[:, cols]])
        return p, R, J, R_WB, p_WB

    def _values(self, q, base_pose):
        """Constraint values (k, 6), Eqs. (11)-(17), with the measures behind them."""
        P = self.p
        p, R, J, R_WB, p_WB = self._kinematics(q, base_pose)
        sigma = np.linalg.svd(J, compute_uv=False)  # min(6, j) values
        info = {"p": p, "R": R, "J": J, "sigma_m": float(sigma.min())}
        info["lambda2"] = damping_factor(info["sigma_m"], P["eps"], P["lambda_max"])
        info["s"] = 1.0 - info["lambda2"] / P["lambda_max"] ** 2  # Eq. (11)
        info["mu"] = float(np.prod(sigma))  # Eq. (12)
        beta = 1.0
        for qi, lim in zip(q, self.q_lim):  # Eq. (13); unlimited joints: factor 1
            if lim is not None:
                lo, hi = lim
                beta *= max(0.0, 1.0 - ((2 * qi - (hi + lo)) / (hi - lo)) ** 2)
        info["beta"] = beta
        alpha = P.get("alpha", np.nan)  # only needed when manipulability is enabled
        info["m"] = (beta * alpha + 1.0 - alpha) * info["mu"]  # Eq. (14)
        n_obj = len(self.objects)
        info["p_obj"], info["p_sphere"] = np.zeros((n_obj, 3)), np.zeros((n_obj, 3))
        info["dp"], info["distance"] = np.zeros((n_obj, 3)), np.zeros(n_obj)
        a_dist = np.ones(6)
        depth = np.zeros(3)  # how far inside the locked zone each axis is (<= 0)
        for k, obj in enumerate(self.objects):  # Algorithm 1
            obj_B = object_in_base(obj, R_WB, p_WB)
            dist, p_obj, p_sphere, n = sphere_object_distance(p, P["radius"], obj_B)
            dp = p_obj - p_sphere
            info["p_obj"][k], info["p_sphere"][k] = p_obj, p_sphere
            info["dp"][k], info["distance"][k] = dp, dist
            for i in range(3):
                if dist <= 0.0:  # touching / penetrating: axes the penetration touches lock
                    d_i = 0.0 if abs(n[i]) > self.axis_tol else 1.0
                    if d_i == 0.0:
                        depth[i] += dist - P["d_min"]
                elif abs(dp[i]) > self.axis_tol:
                    c = abs(dp[i]) if self.axis_distance == "paper" else (dp @ dp) / abs(dp[i])
                    d_i = interpolate(c, P["d_min"], P["d_th"], 0.0, 1.0)
                    depth[i] += min(c - P["d_min"], 0.0)
                else:
                    d_i = 1.0
                a_dist[i] *= d_i  # Eq. (16)
        info["dtheta"] = np.abs(rotation_vector(R @ self.R_ref.T))
        rows, order = [], []
        for name in self.constraints:
            # order: the value, or where it is saturated at 0, how deep the measure is
            # past its lower threshold (<= 0), so that a locked direction can be released.
            if name == "singularity":
                rows.append([interpolate(info["s"], 0.0, 1.0, 0.0, 1.0)] * 6)
                order.append(rows[-1])
            elif name == "manipulability":
                a = interpolate(info["m"], P["m_min"], P["m_th"], 0.0, 1.0)
                rows.append([a] * 6)
                order.append([a if a > 0 else min(info["m"] - P["m_min"], 0.0)] * 6)
            elif name == "distance":
                rows.append(list(a_dist))
                order.append(
                    [a_dist[i] if a_dist[i] > 0 else depth[i] for i in range(3)] + [1.0] * 3
                )
            elif name == "angular":
                a = [
                    interpolate(dt, P["dtheta_th"], P["dtheta_max"], 1.0, 0.0)
                    for dt in info["dtheta"]
                ]
                rows.append([1.0, 1.0, 1.0] + a)
                order.append(
                    [1.0, 1.0, 1.0]
                    + [
                        ai if ai > 0 else -max(dt - P["dtheta_max"], 0.0)
                        for ai, dt in zip(a, info["dtheta"])
                    ]
                )
            else:
                raise ValueError(f"unknown constraint {name!r}")
        k = len(self.constraints)
        info["order"] = np.array(order, dtype=float).reshape(k, 6)
        return np.array(rows, dtype=float).reshape(k, 6), info

    def step(
        self, q, h_ext=None, xdot_ref_tool=None, xdot_ref_base=None, base_pose=(0.0, 0.0, 0.0)
    ):
        P, t = self.p, self.n * self.ts
        self.n += 1  # t advances even on a rejected sample
        q = np.asarray(q, dtype=float)
        h_ext = np.zeros(6) if h_ext is None else np.asarray(h_ext, dtype=float)
        xdot_ref_tool = (
            np.zeros(6) if xdot_ref_tool is None else np.asarray(xdot_ref_tool, dtype=float)
        )
        xdot_ref_base = (
            np.zeros(6) if xdot_ref_base is None else np.asarray(xdot_ref_base, dtype=float)
        )
        base_pose = np.asarray(base_pose, dtype=float)
        state = {
            "t_start": self.t_start.copy(),
            "t_end": self.t_end.copy(),
            "a_start": self.a_start.copy(),
        }
        if not all(
            np.all(np.isfinite(x)) for x in (q, h_ext, xdot_ref_tool, xdot_ref_base, base_pose)
        ):
            return self._rejected(t, state)

        a_real, info = self._values(q, base_pose)
        order_real = info["order"]
        R, J, lambda2 = info["R"], info["J"], info["lambda2"]
        xdot_tool = h_ext / P["B"] + xdot_ref_tool  # Eq. (1)
        xdot = np.concatenate([R @ xdot_tool[:3], R @ xdot_tool[3:]]) + xdot_ref_base  # Eq. (2)

        q_virtual = q + dls(J, lambda2, xdot) * self.ts  # Eq. (18): full twist, real lambda2
        a_virt, info_v = self._values(q_virtual, base_pose)  # Eqs. (19)-(20)
        order_virt = info_v["order"]

        k = len(self.constraints)
        a_each = np.zeros((k, 6))
        for c in range(k):  # Eq. (21)
            for i in range(6):
                if not self.deactivation:
                    a_each[c, i] = a_real[c, i]
                    continue
                st = (
                    self.t_start[c, i],
                    self.t_end[c, i],
                    self.a_start[c, i],
                    self.n_lead[c, i],
                    self.n_lag[c, i],
                )
                a_last = self.a_last[c, i] if self.deactivation_start == "last" else None
                a_each[c, i], st = deactivation_update(
                    st,
                    a_real[c, i],
                    a_virt[c, i],
                    t,
                    P["T_deact"],
                    self.ts,
                    a_last,
                    (order_real[c, i], order_virt[c, i]),
                    self.confirm,
                )
                self.t_start[c, i], self.t_end[c, i], self.a_start[c, i] = st[:3]
                self.n_lead[c, i], self.n_lag[c, i] = st[3:]
                self.a_last[c, i] = a_each[c, i]

        merged = np.ones(6)  # Eq. (22)
        for c in range(k):
            for i in range(6):
                if self.merge == "product":
                    merged[i] = merged[i] * a_each[c, i]
                else:  # "min"
                    merged[i] = min(merged[i], a_each[c, i])
        a = np.array([merged[0], merged[1], 1.0, 1.0, 1.0, merged[5]])  # Eq. (6)

        xdot_arm = a * xdot  # Eq. (3)
        base6 = (1.0 - a) * xdot  # Eq. (4)
        xdot_base = np.array([base6[0], base6[1], base6[5]])
        if self.compensate:  # subtract wz z x r: the base pivots about the TCP
            r = info["p"]
            xdot_base[0] += xdot_base[2] * r[1]
            xdot_base[1] -= xdot_base[2] * r[0]

        qdot = dls(J, lambda2, xdot_arm)  # Eq. (7)
        qdot_scale = velocity_scale(qdot, self.qdot_max) if self.limit_velocities else 1.0
        base_scale = base_velocity_scale(xdot_base, self.base_max) if self.limit_velocities else 1.0

        qdot = qdot * qdot_scale
        scale = 1.0  # no joint past its limit: uniform scaling (docs/safety.md)
        for i, lim in enumerate(self.q_lim):
            if lim is None or self.joint_limit_decel is None:
                continue
            room_up, room_down = lim[1] - q[i], q[i] - lim[0]
            a2 = 2.0 * self.joint_limit_decel
            up = max(0.0, min(math.sqrt(a2 * max(room_up, 0.0)), room_up / self.ts))
            down = max(0.0, min(math.sqrt(a2 * max(room_down, 0.0)), room_down / self.ts))
            if qdot[i] > up:
                scale = min(scale, up / qdot[i])
            elif qdot[i] < -down:
                scale = min(scale, -down / qdot[i])
        qdot = qdot * scale

        return {
            "ok": True,
            "t": t,
            "qdot": qdot,
            "xdot_base": xdot_base * base_scale,
            "a": a,
            "xdot": xdot,
            "xdot_arm": xdot_arm,
            **{
                key: info[key]
                for key in (
                    "sigma_m",
                    "lambda2",
                    "s",
                    "mu",
                    "beta",
                    "m",
                    "p_obj",
                    "p_sphere",
                    "dp",
                    "distance",
                    "dtheta",
                )
            },
            "a_real": a_real,
            "a_virt": a_virt,
            "a_each": a_each,
            "t_start": self.t_start.copy(),
            "t_end": self.t_end.copy(),
            "a_start": self.a_start.copy(),
            "qdot_scale": qdot_scale,
            "base_scale": base_scale,
            "q_virtual": q_virtual,
        }

    def _rejected(self, t, state):
        """Non-finite input: zero commands, state untouched; diagnostics are NaN."""
        k, n, nan = len(self.constraints), len(self.objects), np.nan
        out = {"ok": False, "t": t, "qdot": np.zeros(self.j), "xdot_base": np.zeros(3), **state}
        for key, shape in [
            ("a", 6),
            ("xdot", 6),
            ("xdot_arm", 6),
            ("dtheta", 3),
            ("q_virtual", self.j),
            ("p_obj", (n, 3)),
            ("p_sphere", (n, 3)),
            ("dp", (n, 3)),
            ("distance", n),
            ("a_real", (k, 6)),
            ("a_virt", (k, 6)),
            ("a_each", (k, 6)),
        ]:
            out[key] = np.full(shape, nan)
        for key in ("sigma_m", "lambda2", "s", "mu", "beta", "m", "qdot_scale", "base_scale"):
            out[key] = nan
        return out
