"""One controller sample per ``step()``, Eqs. (1)-(22) with the resolutions of
docs/method.md, in loops and ifs: kinematics from C MuJoCo, closest points from coal."""

import math

import mujoco
import numpy as np

from jaxcollab.reference import equations as eq
from jaxcollab.reference.distance import object_in_base, sphere_object_distance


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
        info["lambda2"] = eq.damping_factor(info["sigma_m"], P["eps"], P["lambda_max"])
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
                    d_i = eq.interpolate(c, P["d_min"], P["d_th"], 0.0, 1.0)
                    depth[i] += min(c - P["d_min"], 0.0)
                else:
                    d_i = 1.0
                a_dist[i] *= d_i  # Eq. (16)
        info["dtheta"] = np.abs(eq.rotation_vector(R @ self.R_ref.T))
        rows, order = [], []
        for name in self.constraints:
            # order: the value, or where it is saturated at 0, how deep the measure is
            # past its lower threshold (<= 0), so that a locked direction can be released.
            if name == "singularity":
                rows.append([eq.interpolate(info["s"], 0.0, 1.0, 0.0, 1.0)] * 6)
                order.append(rows[-1])
            elif name == "manipulability":
                a = eq.interpolate(info["m"], P["m_min"], P["m_th"], 0.0, 1.0)
                rows.append([a] * 6)
                order.append([a if a > 0 else min(info["m"] - P["m_min"], 0.0)] * 6)
            elif name == "distance":
                rows.append(list(a_dist))
                order.append(
                    [a_dist[i] if a_dist[i] > 0 else depth[i] for i in range(3)] + [1.0] * 3
                )
            elif name == "angular":
                a = [
                    eq.interpolate(dt, P["dtheta_th"], P["dtheta_max"], 1.0, 0.0)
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

        q_virtual = q + eq.dls(J, lambda2, xdot) * self.ts  # Eq. (18): full twist, real lambda2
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
                a_each[c, i], st = eq.deactivation_update(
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

        qdot = eq.dls(J, lambda2, xdot_arm)  # Eq. (7)
        qdot_scale = eq.velocity_scale(qdot, self.qdot_max) if self.limit_velocities else 1.0
        base_scale = (
            eq.base_velocity_scale(xdot_base, self.base_max) if self.limit_velocities else 1.0
        )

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
