"""Checks for the bundled MJCF models (``models/``); prints the figures quoted in
models/README.md. A script, not a test (pytest collects ``test_*.py`` only).

Run:  XLA_FLAGS=--xla_cpu_use_fusion_emitters=false python tests/check_models.py [--sigma-bound]

numpy + mujoco (+ scipy for --sigma-bound); only the MJX check imports jaxcollab.
"""

from __future__ import annotations

import os
import pathlib
import sys

os.environ.setdefault("XLA_FLAGS", "--xla_cpu_use_fusion_emitters=false")

import mujoco
import numpy as np

HERE = pathlib.Path(__file__).resolve().parent.parent / "models"
LWR = HERE / "mobile_lwr4.xml"
UR = HERE / "ur_offset6.xml"

# LWR4 standard DH (all a_i = 0).
DH_D = np.array([0.3105, 0.0, 0.4, 0.0, 0.39, 0.0, 0.078])
DH_ALPHA = np.array([np.pi / 2, -np.pi / 2, -np.pi / 2, np.pi / 2, np.pi / 2, -np.pi / 2, 0.0])

# Paper parameters used by the travel checks.
EPS, LAMBDA_MAX = 0.1, 0.1  # Eq. (9)
ALPHA = 0.2  # Eq. (14)
SPHERE_R = 0.15  # virtual TCP sphere
BOX_HALF = np.array([0.5, 0.5, 1.0])  # base body box, centred at B


# ----------------------------------------------------------------------------- helpers
def _rx(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def _rz(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def _hom(r=np.eye(3), p=(0.0, 0.0, 0.0)):
    t = np.eye(4)
    t[:3, :3] = r
    t[:3, 3] = p
    return t


def dh_fk(q, t_b0):
    """TCP pose in B from the DH table: frame_i = frame_{i-1} Rz(q_i) Tz(d_i) Rx(alpha_i)."""
    t = t_b0.copy()
    for qi, di, ai in zip(q, DH_D, DH_ALPHA):
        t = t @ _hom(_rz(qi)) @ _hom(p=(0, 0, di)) @ _hom(_rx(ai))
    return t


def so3_log(r):
    c = np.clip((np.trace(r) - 1) / 2, -1, 1)
    th = np.arccos(c)
    if th < 1e-12:
        return np.zeros(3)
    w = np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]])
    return th * w / (2 * np.sin(th))


def box_distance(p, half=BOX_HALF):
    """Signed distance from point p (in B) to the axis-aligned box centred at B."""
    d = np.abs(p) - half
    return np.linalg.norm(np.maximum(d, 0)) + min(d.max(), 0.0)


class Arm:
    """TCP kinematics in B for a model with base joints base_x/base_y/base_yaw held at 0."""

    def __init__(self, model, arm_joints, site="tcp"):
        self.m = model
        self.d = mujoco.MjData(model)
        self.sid = model.site(site).id
        self.qadr = np.array([model.joint(j).qposadr[0] for j in arm_joints])
        self.dadr = np.array([model.joint(j).dofadr[0] for j in arm_joints])
        self.lo = model.jnt_range[[model.joint(j).id for j in arm_joints], 0]
        self.hi = model.jnt_range[[model.joint(j).id for j in arm_joints], 1]
        self.base_pos = model.body("base").pos.copy()

    def fk_jac(self, q):
        d = self.d
        d.qpos[:] = 0
        d.qpos[self.qadr] = q
        mujoco.mj_kinematics(self.m, d)
        mujoco.mj_comPos(self.m, d)
        jp = np.zeros((3, self.m.nv))
        jr = np.zeros((3, self.m.nv))
        mujoco.mj_jacSite(self.m, d, jp, jr, self.sid)
        # base at its zero pose: B is W translated by base_pos, so W vectors are B vectors
        p = d.site_xpos[self.sid] - self.base_pos
        r = d.site_xmat[self.sid].reshape(3, 3).copy()
        return p, r, np.vstack([jp, jr])[:, self.dadr]

    def measures(self, q):
        _, _, j = self.fk_jac(q)
        s = np.linalg.svd(j, compute_uv=False)
        mu = float(np.prod(s))
        fac = 1 - ((2 * q - (self.hi + self.lo)) / (self.hi - self.lo)) ** 2
        beta = float(np.prod(np.clip(fac, 0, None)))
        return dict(sigma_min=float(s.min()), mu=mu, beta=beta, m=(beta * ALPHA + 1 - ALPHA) * mu)

    def limit_margin_deg(self, q):
        return float(np.rad2deg(np.minimum(q - self.lo, self.hi - q)).min())

    def move(self, q0, v=np.zeros(3), w=np.zeros(3), dist=1.0, ds=1e-3, stop=None):
        """Closed-loop adaptive-DLS IK (Eqs. 7-9) along a straight TCP path in B.

        v: unit linear direction (orientation held) or w: rotation axis (position held),
        advanced by ds per step. Returns a list of (s, sigma_min, m, p, q, err).
        """
        q = q0.copy()
        p0, r0, _ = self.fk_jac(q)
        log = []
        for k in range(1, int(round(dist / ds)) + 1):
            s = k * ds
            pd, rd = p0 + v * s, r0
            if np.linalg.norm(w) > 0:
                ax = w / np.linalg.norm(w)
                kx = np.array([[0, -ax[2], ax[1]], [ax[2], 0, -ax[0]], [-ax[1], ax[0], 0]])
                rd = (np.eye(3) + np.sin(s) * kx + (1 - np.cos(s)) * kx @ kx) @ r0
            for _ in range(3):
                p, r, j = self.fk_jac(q)
                sm = np.linalg.svd(j, compute_uv=False).min()
                lam2 = 0.0 if sm >= EPS else (1 - (sm / EPS) ** 2) * LAMBDA_MAX**2
                e = np.r_[pd - p, so3_log(rd @ r.T)]
                q = q + j.T @ np.linalg.solve(j @ j.T + lam2 * np.eye(6), e)
            p, r, _ = self.fk_jac(q)
            me = self.measures(q)
            err = np.linalg.norm(np.r_[pd - p, so3_log(rd @ r.T)])
            log.append((s, me["sigma_min"], me["m"], p, q.copy(), err))
            if stop is not None and stop(log[-1]):
                break
        return log


# ----------------------------------------------------------------------------- checks
def check_dh(model, n=2000, seed=0):
    arm = Arm(model, [f"j{i}" for i in range(1, 8)])
    mb = model.body("lwr_mount")
    t_b0 = _hom(_quat2mat(mb.quat), mb.pos)
    rng = np.random.default_rng(seed)
    err = 0.0
    for _ in range(n):
        q = rng.uniform(arm.lo, arm.hi)
        p, r, _ = arm.fk_jac(q)
        t = dh_fk(q, t_b0)
        err = max(err, np.abs(t[:3, :3] - r).max(), np.abs(t[:3, 3] - p).max())
    return err


def _quat2mat(q):
    r = np.zeros(9)
    mujoco.mju_quat2Mat(r, np.asarray(q, float))
    return r.reshape(3, 3)


def check_home_and_travel(model):
    arm = Arm(model, [f"j{i}" for i in range(1, 8)])
    key = model.key("home")
    q0 = key.qpos[arm.qadr].copy()
    p, r, _ = arm.fk_jac(q0)
    me = arm.measures(q0)
    out = {
        "home_q_deg": np.round(np.rad2deg(q0), 3),
        "tcp_B": np.round(p, 4),
        "tcp_z_axis_B": np.round(r[:, 2], 4),
        "sphere_clearance": box_distance(p) - SPHERE_R,
        **me,
        "min_limit_margin_deg": arm.limit_margin_deg(q0),
    }
    # +x: stretch until sigma_min < 0.1 (and m < 0.03 for the record)
    lg = arm.move(q0, v=np.array([1.0, 0, 0]), dist=1.0, stop=lambda e: e[1] < EPS and e[2] < 0.03)
    sig = np.array([e[1] for e in lg])
    mm = np.array([e[2] for e in lg])
    s = np.array([e[0] for e in lg])
    out["+x_travel_to_sigma<0.1"] = float(s[np.argmax(sig < EPS)]) if (sig < EPS).any() else None
    out["+x_travel_to_m<0.06"] = float(s[np.argmax(mm < 0.06)]) if (mm < 0.06).any() else None
    out["+x_travel_to_m<0.03"] = float(s[np.argmax(mm < 0.03)]) if (mm < 0.03).any() else None
    i01 = np.argmax(sig < EPS)
    out["+x_min_limit_margin_deg_until_sigma<0.1"] = min(
        arm.limit_margin_deg(e[4]) for e in lg[: i01 + 1]
    )
    # -x: until the sphere touches the box
    lg = arm.move(
        q0, v=np.array([-1.0, 0, 0]), dist=1.0, stop=lambda e: box_distance(e[3]) <= SPHERE_R
    )
    gap = np.array([box_distance(e[3]) - SPHERE_R for e in lg])
    out["-x_travel_to_touch"] = float(lg[-1][0])
    out["-x_touch_reached"] = bool(gap[-1] <= 0)
    out["-x_touched_face_x"] = float(lg[-1][3][0] - SPHERE_R)
    out["-x_min_sigma"] = float(min(e[1] for e in lg))
    out["-x_min_m"] = float(min(e[2] for e in lg))
    out["-x_min_limit_margin_deg"] = min(arm.limit_margin_deg(e[4]) for e in lg)
    out["-x_max_tracking_err"] = float(max(e[5] for e in lg))
    # rotation about B z by +-1 rad (TCP position held)
    for sgn in (+1, -1):
        lg = arm.move(q0, w=np.array([0, 0, sgn * 1.0]), dist=1.0)
        out[f"rot_z{sgn:+d}rad_min_limit_margin_deg"] = min(arm.limit_margin_deg(e[4]) for e in lg)
        out[f"rot_z{sgn:+d}rad_min_sigma"] = float(min(e[1] for e in lg))
        out[f"rot_z{sgn:+d}rad_max_tracking_err"] = float(max(e[5] for e in lg))
    return out


def check_hold(model, seconds=2.0):
    d = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, d, model.key("home").id)
    q0 = d.qpos.copy()
    d.ctrl[:] = 0
    for _ in range(int(round(seconds / model.opt.timestep))):
        mujoco.mj_step(model, d)
    return bool(np.isfinite(d.qpos).all()), np.abs(d.qpos - q0)


def check_tracking(model, cmd=0.2, seconds=0.2):
    res = {}
    for a in range(model.nu):
        d = mujoco.MjData(model)
        mujoco.mj_resetDataKeyframe(model, d, model.key("home").id)
        d.ctrl[:] = 0
        d.ctrl[a] = cmd
        for _ in range(int(round(seconds / model.opt.timestep))):
            mujoco.mj_step(model, d)
        dof = model.jnt_dofadr[model.actuator_trnid[a, 0]]
        others = np.delete(np.abs(d.qvel), dof).max()
        res[model.actuator(a).name] = (d.qvel[dof] / cmd - 1.0, others)
    return res


def check_mjx(model, ctrl, steps=200):
    import jax

    from jaxcollab.sim._mjx import mjx

    mx = mjx.put_model(model)
    d = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, d, model.key("home").id)
    d.ctrl[:] = ctrl
    dx = mjx.put_data(model, d)

    @jax.jit
    def rollout(dx):
        return jax.lax.scan(lambda c, _: (mjx.step(mx, c), None), dx, None, length=steps)[0]

    dx = rollout(dx)
    for _ in range(steps):
        mujoco.mj_step(model, d)
    qx = np.asarray(dx.qpos)
    return bool(np.isfinite(qx).all()), float(np.abs(qx - d.qpos).max()), str(qx.dtype)


# UR5 DH (frame_i = frame_{i-1} Rz(q_i) Tz(d_i) Tx(a_i) Rx(alpha_i)) and the fixed
# transforms documented at the top of ur_offset6.xml.
UR_D = np.array([0.089159, 0.0, 0.0, 0.10915, 0.09465, 0.0823])
UR_A = np.array([0.0, -0.425, -0.39225, 0.0, 0.0, 0.0])
UR_ALPHA = np.array([np.pi / 2, 0.0, 0.0, np.pi / 2, -np.pi / 2, 0.0])


def _ry(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def ur_dh_fk(q):
    t = _hom(_rz(np.pi), (0.15, 0.0, 0.4))  # T_B0
    for qi, di, ai, al in zip(q, UR_D, UR_A, UR_ALPHA):
        t = t @ _hom(_rz(qi)) @ _hom(p=(ai, 0, di)) @ _hom(_rx(al))
    return t @ _hom(p=(0.01, 0, 0.14)) @ _hom(_rz(np.pi / 4)) @ _hom(_ry(np.pi / 12))  # T_tool


def check_ur(model, n=2000, seed=0):
    out = {}
    arm = Arm(model, ["shoulder_pan", "shoulder_lift", "elbow", "wrist_1", "wrist_2", "wrist_3"])
    rng = np.random.default_rng(seed)
    err = 0.0
    for _ in range(n):
        q = rng.uniform(arm.lo, arm.hi)
        p, r, _ = arm.fk_jac(q)
        t = ur_dh_fk(q)
        err = max(err, np.abs(t[:3, :3] - r).max(), np.abs(t[:3, 3] - p).max())
    out["max_|tcp - DH*T_tool|"] = err
    out["qpos_adr_of_arm_joints"] = arm.qadr.tolist()
    q0 = model.key("home").qpos[arm.qadr]
    out.update({f"home_{k}": v for k, v in arm.measures(q0).items()})
    out["home_min_limit_margin_deg"] = arm.limit_margin_deg(q0)
    p, r, _ = arm.fk_jac(q0)
    out["home_tcp_B"] = np.round(p, 4)
    out["home_tcp_z_axis_B"] = np.round(r[:, 2], 4)
    out["home_sphere_clearance_to_base_box"] = box_distance(p, np.array([0.3, 0.3, 0.4])) - SPHERE_R
    ok, drift = check_hold(model)
    out["hold_2s_finite"] = ok
    out["hold_2s_max_drift"] = float(drift.max())
    d = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, d, model.key("home").id)
    rng = np.random.default_rng(1)
    lo, hi = model.actuator_ctrlrange.T
    for k in range(3000):
        if k % 500 == 0:
            d.ctrl[:] = rng.uniform(lo, hi) * 0.5
        mujoco.mj_step(model, d)
    out["random_cmd_3s_finite"] = bool(np.isfinite(d.qpos).all() and np.isfinite(d.qvel).all())
    out["random_cmd_3s_max_qvel"] = float(np.abs(d.qvel).max())
    return out


def sigma_min_upper_bound(model, margin_deg=25.0, starts=60, seed=1):
    """Best sigma_min of the LWR4 TCP Jacobian over all q at least margin_deg from the limits.

    Multi-start L-BFGS-B (needs scipy); used to show that sigma_min >= 0.25 at home is
    incompatible with 25 deg joint margins for this TCP (run with --sigma-bound).
    """
    from scipy.optimize import minimize

    arm = Arm(model, [f"j{i}" for i in range(1, 8)])
    mg = np.deg2rad(margin_deg)
    bounds = list(zip(arm.lo + mg, arm.hi - mg))
    rng = np.random.default_rng(seed)
    best, qbest = 0.0, None
    for _ in range(starts):
        r = minimize(
            lambda q: -arm.measures(q)["sigma_min"],
            rng.uniform(arm.lo * 0.7, arm.hi * 0.7),
            bounds=bounds,
            method="L-BFGS-B",
        )
        if -r.fun > best:
            best, qbest = -r.fun, r.x
    return best, qbest


def main():
    np.set_printoptions(precision=5, suppress=True)
    m = mujoco.MjModel.from_xml_path(str(LWR))
    print("== mobile_lwr4.xml")
    print(
        f"nq={m.nq} nv={m.nv} nu={m.nu} total mass={m.body_subtreemass[0]:.2f} kg, "
        f"arm incl. mount={m.body_subtreemass[m.body('lwr_mount').id]:.2f} kg"
    )
    print(f"max |MuJoCo tcp pose - DH product| over 2000 random q: {check_dh(m):.3e}")
    for k, v in check_home_and_travel(m).items():
        print(f"  {k}: {v}")
    ok, drift = check_hold(m)
    print(
        f"hold 2 s, zero command: finite={ok}, max |dq| arm={drift[3:].max():.3e} rad, "
        f"base={drift[:3].max():.3e}"
    )
    print(
        "tracking, 0.2 (rad|m)/s for 0.2 s, one joint at a time: rel. error, max |qdot| of others"
    )
    for k, (e, o) in check_tracking(m).items():
        print(f"  {k:13s} {100 * e:+.4f} %   {o:.2e}")
    alt = np.where(np.arange(m.nu) % 2, -1.0, 1.0)
    ctrl = np.zeros(m.nu)
    print(
        "mjx 200 steps vs mj_step (zero command): finite=%s max|dq|=%.2e dtype=%s"
        % check_mjx(m, ctrl)
    )
    ctrl = np.r_[0.1, -0.1, 0.2, 0.2 * alt[3:]]
    print(
        "mjx 200 steps vs mj_step (moving, forces within forcerange): finite=%s max|dq|=%.2e dtype=%s"
        % check_mjx(m, ctrl)
    )
    # A step command this large saturates several servos at their forcerange for a few ms;
    # MJX and C MuJoCo then differ (see README): reported, not asserted.
    print(
        "mjx 200 steps vs mj_step (moving, 0.3 step, forces saturated): finite=%s max|dq|=%.2e dtype=%s"
        % check_mjx(m, 0.3 * alt)
    )

    if "--sigma-bound" in sys.argv:
        for mg in (0.0, 18.0, 25.0):
            b, qb = sigma_min_upper_bound(m, mg)
            print(
                f"max sigma_min with joints >= {mg:g} deg from limits: {b:.4f} at q(deg)={np.round(np.rad2deg(qb), 1)}"
            )

    mu = mujoco.MjModel.from_xml_path(str(UR))
    print("== ur_offset6.xml")
    print(f"nq={mu.nq} nv={mu.nv} nu={mu.nu} total mass={mu.body_subtreemass[0]:.2f} kg")
    for k, v in check_ur(mu).items():
        print(f"  {k}: {v}")
    alt = np.where(np.arange(mu.nu) % 2, -1.0, 1.0)
    print(
        "mjx 200 steps vs mj_step (moving, forces within forcerange): finite=%s max|dq|=%.2e dtype=%s"
        % check_mjx(mu, 0.1 * alt)
    )
    print(
        "mjx 200 steps vs mj_step (moving, 0.3 step, forces saturated): finite=%s max|dq|=%.2e dtype=%s"
        % check_mjx(mu, 0.3 * alt)
    )


if __name__ == "__main__":
    main()
