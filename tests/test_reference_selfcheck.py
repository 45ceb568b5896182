# ruff: noqa: E501, E731
"""Checks of the NumPy oracle itself (jaxcollab.reference) against closed forms."""

import sys

import numpy as np
import pytest

from jaxcollab import reference as ref

L1, L2 = 0.5, 0.4

ARM = f"""
      <body name="link1">
        <joint name="j1" type="hinge" axis="0 0 1"/>
        <geom type="capsule" fromto="0 0 0 {L1} 0 0" size="0.02"/>
        <body name="link2" pos="{L1} 0 0">
          <joint name="j2" type="hinge" axis="0 0 1" range="-150 150"/>
          <geom type="capsule" fromto="0 0 0 {L2} 0 0" size="0.02"/>
          <site name="tcp" pos="{L2} 0 0"/>
        </body>
      </body>"""
ACTUATORS = """
  <actuator>
    <velocity joint="j1" kv="1" ctrlrange="-2 2"/>
    <velocity joint="j2" kv="1" ctrlrange="-3 1.5"/>
    <position joint="j2" kp="10" ctrlrange="-0.1 0.1"/>
  </actuator>"""
PLANAR_2R = f"<mujoco><worldbody>{ARM}\n</worldbody>{ACTUATORS}</mujoco>"
MOBILE_2R = f"""<mujoco><worldbody>
  <body name="base">
    <inertial pos="0 0 0" mass="10" diaginertia="1 1 1"/>
    <joint name="base_x" type="slide" axis="1 0 0"/>
    <joint name="base_y" type="slide" axis="0 1 0"/>
    <joint name="base_yaw" type="hinge" axis="0 0 1"/>
    <body name="mount" pos="0.1 0 0.3">{ARM}
    </body>
  </body></worldbody>{ACTUATORS}
  <actuator><velocity joint="base_x" kv="1" ctrlrange="-0.5 0.5"/></actuator></mujoco>"""

PARAMS = dict(
    B=np.full(6, 10.0),
    eps=0.1,
    lambda_max=0.1,
    m_min=0.03,
    m_th=0.06,
    alpha=0.2,
    d_min=0.001,
    d_th=0.05,
    radius=0.05,
    dtheta_th=0.5,
    dtheta_max=1.0,
    T_deact=0.01,
)


def planar_jacobian(q):
    """Analytic 6x2 Jacobian of the planar 2R arm: linear rows x, y and angular row z."""
    s1, c1 = np.sin(q[0]), np.cos(q[0])
    s12, c12 = np.sin(q[0] + q[1]), np.cos(q[0] + q[1])
    J = np.zeros((6, 2))
    J[0] = [-L1 * s1 - L2 * s12, -L2 * s12]
    J[1] = [L1 * c1 + L2 * c12, L2 * c12]
    J[5] = [1.0, 1.0]
    return J


def controller(mjcf=PLANAR_2R, base_joints=(), q0=(0.3, 1.0), **kw):
    kw.setdefault("constraints", ())
    return ref.ReferenceController(
        mjcf, params=PARAMS, arm_joints=["j1", "j2"], base_joints=base_joints, q0=q0, **kw
    )


def rodrigues(w):
    th = np.linalg.norm(w)
    K = np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]]) / th
    return np.eye(3) + np.sin(th) * K + (1 - np.cos(th)) * K @ K


# --- Eq. (10) ------------------------------------------------------------------------------
def test_interpolate_fig1():
    f = lambda c: ref.interpolate(c, 2.0, 10.0, 1.0, 0.0)
    assert f(2.0) == 1.0 and f(10.0) == 0.0 and f(-5.0) == 1.0 and f(50.0) == 0.0
    assert f(6.0) == pytest.approx(0.5, abs=1e-15)
    ys = [f(c) for c in np.linspace(0.0, 12.0, 1001)]
    assert np.all(np.diff(ys) <= 0.0) and min(ys) >= 0.0 and max(ys) <= 1.0
    h = 1e-4  # flat ends: first derivative O(h^2) on the inside of each end
    assert abs(f(2.0 + h) - f(2.0)) / h < 1e-6 and abs(f(10.0) - f(10.0 - h)) / h < 1e-6


# --- Eqs. (8)-(9) --------------------------------------------------------------------------
def test_damping_factor():
    assert ref.damping_factor(0.2, 0.1, 0.1) == 0.0 and ref.damping_factor(0.1, 0.1, 0.1) == 0.0
    assert ref.damping_factor(0.0, 0.1, 0.1) == pytest.approx(0.01)
    assert ref.damping_factor(0.05, 0.1, 0.1) == pytest.approx(0.75 * 0.01)


@pytest.mark.parametrize("shape", [(6, 2), (6, 6), (6, 7)])
def test_dls_is_pinv_when_undamped_and_bounded_when_damped(shape):
    rng = np.random.default_rng(shape[1])
    J = rng.normal(size=shape)
    T = np.column_stack([ref.dls(J, 0.0, e) for e in np.eye(6)])
    np.testing.assert_allclose(T, np.linalg.pinv(J), atol=1e-10)
    lam = 0.3
    T = np.column_stack([ref.dls(J, lam**2, e) for e in np.eye(6)])
    assert np.linalg.norm(T, 2) <= 1.0 / (2.0 * lam) + 1e-12
    np.testing.assert_allclose(
        T, np.linalg.solve(J.T @ J + lam**2 * np.eye(shape[1]), J.T), atol=1e-12
    )


# --- kinematics and manipulability on the planar 2R arm ------------------------------------
@pytest.mark.parametrize("q", [(0.3, 1.0), (-1.2, 0.0), (2.0, -2.5), (0.0, np.pi / 2)])
def test_planar_2r_kinematics_and_singular_values(q):
    ctrl = controller()
    p, R, J, R_WB, p_WB = ctrl._kinematics(np.array(q), ())
    tip = [
        L1 * np.cos(q[0]) + L2 * np.cos(q[0] + q[1]),
        L1 * np.sin(q[0]) + L2 * np.sin(q[0] + q[1]),
        0,
    ]
    np.testing.assert_allclose(p, tip, atol=1e-12)
    np.testing.assert_allclose(R, rodrigues(np.array([0, 0, q[0] + q[1] + 1e-300])), atol=1e-12)
    np.testing.assert_allclose(J, planar_jacobian(q), atol=1e-12)
    a, info = ctrl._values(np.array(q), ())
    sigma = np.linalg.svd(planar_jacobian(q), compute_uv=False)
    assert info["sigma_m"] == pytest.approx(sigma.min(), abs=1e-12)
    # det of the planar 2x2 block is l1 l2 sin q2; the wz row adds |col1 - col2|^2 = l1^2:
    # det(J^T J) = (l1 l2 sin q2)^2 + l1^2, so the 6x2 J is never singular.
    assert np.linalg.det(planar_jacobian(q)[:2]) == pytest.approx(L1 * L2 * np.sin(q[1]), abs=1e-12)
    assert info["mu"] == pytest.approx(np.sqrt((L1 * L2 * np.sin(q[1])) ** 2 + L1**2), abs=1e-12)
    lim = np.deg2rad(150.0)  # j1 unlimited: factor 1
    assert info["beta"] == pytest.approx(1 - (q[1] / lim) ** 2, abs=1e-12)
    assert info["m"] == pytest.approx((0.2 * info["beta"] + 0.8) * info["mu"], abs=1e-12)


def test_velocity_limits_from_velocity_actuators_only():
    ctrl = controller()
    np.testing.assert_array_equal(ctrl.qdot_max, [2.0, 1.5])  # the <position> actuator is ignored
    np.testing.assert_array_equal(ctrl.base_max, [np.inf] * 3)
    assert np.all(
        controller(MOBILE_2R, ("base_x", "base_y", "base_yaw")).base_max == [0.5, np.inf, np.inf]
    )
    assert ref.velocity_scale([4.0, -0.5], [2.0, 1.5]) == 0.5
    assert ref.velocity_scale([0.0, 0.0], [2.0, 1.5]) == 1.0


def test_step_without_constraints_is_pinv_and_scaled():
    ctrl = controller(limit_velocities=True)
    q = np.array([0.3, 1.0])
    xdot = np.array([0.4, -0.2, 0.0, 0.0, 0.0, 0.3])
    out = ctrl.step(q, xdot_ref_base=xdot)
    qdot = np.linalg.pinv(planar_jacobian(q)) @ xdot
    scale = min(1.0, 2.0 / abs(qdot[0]), 1.5 / abs(qdot[1]))
    assert out["ok"] and out["t"] == 0.0 and out["qdot_scale"] == pytest.approx(scale)
    np.testing.assert_allclose(out["qdot"], scale * qdot, atol=1e-12)
    np.testing.assert_allclose(out["a"], np.ones(6))
    np.testing.assert_allclose(out["xdot_base"], np.zeros(3))
    np.testing.assert_allclose(out["q_virtual"], q + qdot * 1e-3, atol=1e-14)
    # Eqs. (1)-(2): a tool-frame wrench is divided by B and rotated into B.
    h = np.array([1.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    out = ctrl.step(q, h_ext=h)
    c, s = np.cos(1.3), np.sin(1.3)
    np.testing.assert_allclose(out["xdot"], [0.1 * c, 0.1 * s, 0, 0, 0, 0], atol=1e-12)
    assert out["t"] == pytest.approx(1e-3)


def test_non_finite_input_is_rejected_without_state_change():
    ctrl = controller(constraints=("singularity",))
    ctrl.step(np.array([0.3, 1.0]))
    before = (ctrl.t_start.copy(), ctrl.t_end.copy(), ctrl.a_start.copy())
    out = ctrl.step(np.array([np.nan, 1.0]))
    assert not out["ok"] and np.all(out["qdot"] == 0) and np.all(out["xdot_base"] == 0)
    for x, y in zip(before, (ctrl.t_start, ctrl.t_end, ctrl.a_start)):
        np.testing.assert_array_equal(x, y)
    assert ctrl.step(np.array([0.3, 1.0]))["t"] == pytest.approx(2e-3)


# --- Eq. (17) ------------------------------------------------------------------------------
@pytest.mark.parametrize("seed", range(10))
def test_rotation_vector_inverts_rodrigues(seed):
    rng = np.random.default_rng(seed)
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    for angle in (1e-9, 0.3, 2.0, np.pi - 1e-7):
        np.testing.assert_allclose(
            ref.rotation_vector(rodrigues(angle * axis)), angle * axis, atol=1e-8
        )
    np.testing.assert_allclose(
        np.abs(ref.rotation_vector(rodrigues(np.pi * axis))), np.pi * np.abs(axis), atol=1e-8
    )


def test_angular_constraint_on_the_planar_arm():
    ctrl = controller(constraints=("angular",), q0=(0.0, 0.0))
    a, info = ctrl._values(np.array([0.5, 0.25]), ())
    np.testing.assert_allclose(info["dtheta"], [0, 0, 0.75], atol=1e-12)
    np.testing.assert_allclose(a[0], [1, 1, 1, 1, 1, ref.interpolate(0.75, 0.5, 1.0, 1.0, 0.0)])


# --- Algorithm 1 and Eq. (16): coal vs closed forms ----------------------------------------
def test_coal_box_closest_points_and_penetration_direction():
    rng = np.random.default_rng(0)
    R = rodrigues(np.array([0.3, -0.2, 0.5]))
    box = dict(
        type="box",
        frame="base",
        center=np.array([0.1, 0.0, 0.2]),
        R=R,
        half_size=np.array([0.5, 0.3, 1.0]),
    )
    for _ in range(200):
        c = rng.uniform(-1.2, 1.2, size=3)
        local = R.T @ (c - box["center"])
        inside = np.all(np.abs(local) < box["half_size"])
        if inside:  # nearest face
            gap = box["half_size"] - np.abs(local)
            i = np.argmin(gap)
            near = local.copy()
            near[i] = np.sign(local[i]) * box["half_size"][i]
            signed = -gap[i]
        else:
            near = np.clip(local, -box["half_size"], box["half_size"])
            signed = np.linalg.norm(local - near)
        p_near = box["center"] + R @ near
        dist, p_obj, p_sphere, n = ref.sphere_object_distance(c, 0.15, box)
        assert dist == pytest.approx(signed - 0.15, abs=1e-9)
        np.testing.assert_allclose(p_obj, p_near, atol=1e-9)
        direction = (p_near - c) / np.linalg.norm(p_near - c)
        np.testing.assert_allclose(n, direction, atol=1e-9)
        if dist > 0:
            np.testing.assert_allclose(p_sphere, c + 0.15 * direction, atol=1e-9)


def test_coal_other_primitives_closed_form():
    c = np.array([0.3, 0.2, 0.6])
    r = 0.15
    sph = dict(type="sphere", frame="base", center=np.array([0.0, 0.0, 0.1]), radius=0.2)
    d, p_obj, _, _ = ref.sphere_object_distance(c, r, sph)
    u = (c - sph["center"]) / np.linalg.norm(c - sph["center"])
    assert d == pytest.approx(np.linalg.norm(c - sph["center"]) - 0.35, abs=1e-9)
    np.testing.assert_allclose(p_obj, sph["center"] + 0.2 * u, atol=1e-9)
    hs = dict(
        type="halfspace", frame="base", normal=np.array([0.0, 0.0, 2.0]), offset=0.4
    )  # z <= 0.2
    d, p_obj, p_sphere, _ = ref.sphere_object_distance(c, r, hs)
    assert d == pytest.approx(0.6 - 0.2 - r, abs=1e-9)
    np.testing.assert_allclose(p_obj, [0.3, 0.2, 0.2], atol=1e-9)
    np.testing.assert_allclose(p_sphere, [0.3, 0.2, 0.45], atol=1e-9)
    cap = dict(
        type="capsule",
        frame="base",
        p0=np.array([0.0, 0.0, 0.0]),
        p1=np.array([0.0, 1.0, 1.0]),
        radius=0.1,
    )
    axis = cap["p1"] / np.linalg.norm(cap["p1"])
    foot = (c @ axis) * axis
    d, p_obj, _, _ = ref.sphere_object_distance(c, r, cap)
    assert d == pytest.approx(np.linalg.norm(c - foot) - 0.25, abs=1e-9)
    np.testing.assert_allclose(p_obj, foot + 0.1 * (c - foot) / np.linalg.norm(c - foot), atol=1e-9)


def test_without_coal_the_distances_name_the_extra(monkeypatch):
    """coal is a test extra: the oracle imports it at first use, and says where it is."""
    monkeypatch.setitem(sys.modules, "coal", None)  # import coal fails
    sph = dict(type="sphere", frame="base", center=np.zeros(3), radius=0.2)
    with pytest.raises(ImportError, match=r"coal.*pip install 'jaxcollab\[test\]'"):
        ref.sphere_object_distance(np.ones(3), 0.1, sph)


def test_distance_constraint_paper_ray_and_penetration():
    wall = dict(type="halfspace", frame="base", normal=[-1.0, 0.0, 0.0], offset=-0.75)  # x >= 0.75
    q = np.array([0.3, 1.0])
    tip_x = L1 * np.cos(0.3) + L2 * np.cos(1.3)
    gap = 0.75 - tip_x - PARAMS["radius"]  # > 0
    for mode in ("paper", "ray"):
        ctrl = controller(constraints=("distance",), objects=[wall], axis_distance=mode)
        a, info = ctrl._values(q, ())
        assert info["distance"][0] == pytest.approx(gap, abs=1e-12)
        np.testing.assert_allclose(a[0], [ref.interpolate(gap, 0.001, 0.05, 0, 1), 1, 1, 1, 1, 1])
    tilted = dict(type="halfspace", frame="base", normal=[1.0, 1.0, 0.0], offset=0.95)
    gaps = {}
    for mode in ("paper", "ray"):
        ctrl = controller(constraints=("distance",), objects=[tilted], axis_distance=mode)
        a, info = ctrl._values(q, ())
        g = info["distance"][0]
        gaps[mode] = g
        each = g / np.sqrt(2) if mode == "paper" else g * np.sqrt(2)
        expect = ref.interpolate(each, 0.001, 0.05, 0, 1)
        np.testing.assert_allclose(a[0], [expect, expect, 1, 1, 1, 1], atol=1e-12)
    inside = dict(type="halfspace", frame="base", normal=[1.0, 0.0, 0.0], offset=tip_x + 0.01)
    a, info = controller(constraints=("distance",), objects=[inside])._values(q, ())
    assert info["distance"][0] < 0
    np.testing.assert_array_equal(a[0], [0, 1, 1, 1, 1, 1])


def test_world_objects_follow_the_base_pose():
    pose = (1.0, -0.5, 0.7)
    ball_W = np.array([1.5, 0.3, 0.3])
    objs = [dict(type="sphere", frame="world", center=ball_W, radius=0.1)]
    ctrl = controller(
        MOBILE_2R, ("base_x", "base_y", "base_yaw"), constraints=("distance",), objects=objs
    )
    q = np.array([0.3, 1.0])
    p0, R0, J0, _, _ = ctrl._kinematics(q, (0.0, 0.0, 0.0))
    p, R, J, R_WB, p_WB = ctrl._kinematics(q, pose)
    for x, x0 in zip((p, R, J), (p0, R0, J0)):  # B-frame quantities ignore the base pose
        np.testing.assert_allclose(x, x0, atol=1e-12)
    np.testing.assert_allclose(p_WB, [1.0, -0.5, 0.0], atol=1e-12)
    np.testing.assert_allclose(R_WB, rodrigues(np.array([0, 0, 0.7])), atol=1e-12)
    ball_B = R_WB.T @ (ball_W - p_WB)
    _, info = ctrl._values(q, pose)
    assert info["distance"][0] == pytest.approx(
        np.linalg.norm(ball_B - p) - 0.1 - PARAMS["radius"], abs=1e-9
    )


# --- Eq. (21) ------------------------------------------------------------------------------
def test_deactivation_state_machine():
    T, st = 0.01, (0.0, 0.0, 1.0, 0, 0)
    a, st = ref.deactivation_update(st, 0.5, 0.5, 0.000, T)  # equal: nothing happens
    assert a == 0.5 and st[:3] == (0.0, 0.0, 1.0)
    a, st = ref.deactivation_update(st, 0.5, 0.6, 0.001, T)  # trigger
    assert a == 0.5 and st[:3] == (0.001, 0.001 + T, 0.5)
    a, st = ref.deactivation_update(st, 0.3, 0.3, 0.006, T)  # running: ramp, whatever a_r
    assert a == pytest.approx(0.75) and st[:3] == (0.001, 0.011, 0.5)
    a, st = ref.deactivation_update(st, 0.9, 0.95, 0.008, T)
    assert a == pytest.approx(ref.interpolate(0.008, 0.001, 0.011, 0.5, 1.0))
    a, st = ref.deactivation_update(st, 0.4, 0.39, 0.009, T)  # cancelled
    assert a == 0.4 and st[:3] == (0.001, 0.001, 0.5)
    a, st = ref.deactivation_update(st, 0.4, 0.41, 0.010, T)  # re-trigger
    assert a == 0.4 and st[:3] == (0.010, 0.010 + T, 0.4)
    a, st = ref.deactivation_update(st, 0.7, 0.7, 0.010 + T, T)  # t == t_end: ramp at 1
    assert a == 1.0 and st[1] == 0.010 + T
    a, st = ref.deactivation_update(st, 0.7, 0.7, 0.011 + T, T)  # t > t_end: a_r
    assert a == 0.7


def test_deactivation_confirmation():
    """confirm = 3: idle, leads less lags (never below 0) must reach 3 to start a ramp;
    running, lags less leads must reach 3 to cancel it; ties count for neither."""
    T, st = 0.1, (0.0, 0.0, 1.0, 0, 0)
    go = lambda st, a_r, a_v, t: ref.deactivation_update(st, a_r, a_v, t, T, confirm=3)
    for t, a_v in ((0.001, 0.6), (0.002, 0.6), (0.003, 0.4), (0.004, 0.5), (0.005, 0.6)):
        a, st = go(st, 0.5, a_v, t)  # counts 1, 2, 1, 1, 2
        assert a == 0.5 and st[1] == 0.0, f"not yet at {t}"
    a, st = go(st, 0.5, 0.6, 0.006)  # 3
    assert a == 0.5 and st[:3] == (0.006, 0.006 + T, 0.5)
    for t, a_v in ((0.007, 0.4), (0.008, 0.4), (0.009, 0.6), (0.010, 0.5), (0.011, 0.4)):
        a, st = go(st, 0.5, a_v, t)  # lag counts 1, 2, 1, 1, 2
        assert a == pytest.approx(ref.interpolate(t, 0.006, 0.006 + T, 0.5, 1.0)), t
    a, st = go(st, 0.5, 0.4, 0.012)  # 3: cancelled
    assert a == 0.5 and st[1] == st[0]


def test_step_uses_deactivation_and_virtual_arm():
    # Arm against a wall at x <= ... on its +x side: a twist away from the wall (-x) makes
    # a_v > a_r, which triggers the ramp; a twist toward it does not.
    q = np.array([0.3, 1.0])
    tip_x = L1 * np.cos(0.3) + L2 * np.cos(1.3)
    wall = dict(
        type="halfspace", frame="base", normal=[-1.0, 0.0, 0.0], offset=-(tip_x + 0.02 + 0.05)
    )
    ctrl = controller(constraints=("distance",), objects=[wall], deactivation_confirm=0)
    out = ctrl.step(q, xdot_ref_base=[0.5, 0, 0, 0, 0, 0])  # toward the wall
    assert out["a_virt"][0, 0] < out["a_real"][0, 0] and out["t_end"][0, 0] == 0.0
    out = ctrl.step(q, xdot_ref_base=[-0.5, 0, 0, 0, 0, 0])  # away from it
    assert out["a_virt"][0, 0] > out["a_real"][0, 0]
    assert out["t_start"][0, 0] == pytest.approx(1e-3) and out["t_end"][0, 0] == pytest.approx(
        1e-3 + 0.01
    )
    assert out["a_each"][0, 0] == out["a_real"][0, 0] == out["a"][0]
    np.testing.assert_allclose(
        out["xdot_arm"] + np.r_[out["xdot_base"][:2], 0, 0, 0, out["xdot_base"][2]],
        out["xdot"],
        atol=1e-15,
    )


def test_merge_product_and_min():
    q = np.array([0.5, 0.25])
    for merge in ("product", "min"):
        ctrl = controller(constraints=("angular", "manipulability"), q0=(0.0, 0.0), merge=merge)
        out = ctrl.step(q)
        a_ang = ref.interpolate(0.75, 0.5, 1.0, 1.0, 0.0)
        a_man = ref.interpolate(out["m"], 0.03, 0.06, 0.0, 1.0)
        want = a_ang * a_man if merge == "product" else min(a_ang, a_man)
        np.testing.assert_allclose(out["a"], [a_man, a_man, 1, 1, 1, want], atol=1e-15)
