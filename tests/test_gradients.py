"""Gradients of the controller with respect to every parameter: finite differences
where the rules are smooth, and finite (never NaN) at the degenerate points."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxcollab as jc

from helpers import DTYPE, X64

# The method "auto" lowers to on this backend, traced alone: "auto" itself traces and
# differentiates both platform branches for one program (docs/gpu.md, dls.for_backend).
METHOD = jc.dls.for_backend("auto")
CONFIG = jc.ControllerConfig(ts=1e-2, singular_values=METHOD)
N = 12  # samples of the short closed-loop rollout


def rollout_loss(params, robot, state, q0, h_ext, twist, config=CONFIG):
    """A scalar of everything the controller commands over a short kinematic rollout."""
    w = jnp.linspace(0.5, 1.5, robot.nj, dtype=q0.dtype)

    def tick(carry, _):
        state, q = carry
        inputs = jc.ControllerInputs.create(q, h_ext=h_ext, xdot_ref_base=twist)
        state, out = jc.step(robot, params, state, inputs, config)
        loss = jnp.sum(w * out.qdot) + jnp.sum(out.xdot_base) + jnp.sum(out.a)
        return (state, q + out.qdot * config.ts), loss

    _, losses = jax.lax.scan(tick, (state, q0), None, length=N)
    return jnp.sum(losses)


def in_band_params(robot, q):
    """Thresholds placed so that every constraint is inside its transition band at q."""
    p = jc.ControllerParams.paper(dtype=DTYPE)
    state = jc.init(robot, p, q)
    _, out = jc.step(
        robot, p, state, jc.ControllerInputs.create(jnp.asarray(q, DTYPE)), jc.ControllerConfig()
    )
    d, dist = out.diag, out.diag.measures["distance"]
    m = float(out.diag.measures["manipulability"]["m"])
    dp = np.abs(np.asarray(dist["p_obj"][0] - dist["p_sphere"][0]))
    return jc.ControllerParams.paper(
        dtype=DTYPE,
        eps=1.5 * float(d.sigma_m),
        lambda_max=0.2,
        m_min=0.6 * m,
        m_th=1.5 * m,
        alpha=0.4,
        d_min=0.5 * dp.max(),
        d_th=1.5 * dp.max(),
        radius=0.15,
        dtheta_th=0.05,
        dtheta_max=0.5,
        T_deact=0.052,  # t_end (and t_end + Ts/2) off the sample grid
        B=(40.0, 50.0, 60.0, 4.0, 5.0, 6.0),
    )


@pytest.mark.skipif(
    not X64,
    reason="finite differences need float64 (a float32 central difference is round-off: eps / h ~ 1e-3 at h = 1e-4); the float64 pass runs it",
)
def test_rollout_gradients_match_finite_differences(lwr):
    q0 = jnp.asarray(lwr.q_home, DTYPE)
    params = in_band_params(lwr, q0)
    R_ref = np.asarray(jc.spatial.rot_z(jnp.asarray(0.2)) @ jc.tcp_pose(lwr, q0)[1])
    state = jc.init(lwr, params, q0, CONFIG, R_ref=R_ref)
    h_ext = jnp.asarray([8.0, -3.0, 2.0, 0.5, -0.2, 0.3])
    twist = jnp.asarray([0.1, 0.0, 0.0, 0.0, 0.0, 0.2])  # away from the base box: ramps run
    f = jax.jit(lambda p: rollout_loss(p, lwr, state, q0, h_ext, twist))
    grads = jax.grad(f)(params).flat()
    # A ramp of Eq. (21) must run for T_deact to matter.
    for name, value in params.flat().items():
        g = np.asarray(grads[name])
        if name == "axis_tol":  # enters only through comparisons: no gradient by design
            assert np.all(g == 0)
            continue
        value = np.asarray(value)
        fd = np.zeros_like(value)
        for idx in np.ndindex(value.shape):
            h = 1e-6 * max(1.0, abs(value[idx]))
            up, dn = value.copy(), value.copy()
            up[idx] += h
            dn[idx] -= h
            fd[idx] = (
                f(params.replace(**{name: jnp.asarray(up)}))
                - f(params.replace(**{name: jnp.asarray(dn)}))
            ) / (2 * h)
        assert np.any(fd != 0), f"{name}: the scenario must exercise it"
        np.testing.assert_allclose(g, fd, rtol=1e-4, atol=1e-6, err_msg=name)


# One program per rule for the three points (the same robot structure: one sphere
# object, far away but where it touches): compiled once, not once per point.
_grad = jax.jit(jax.grad(rollout_loss), static_argnums=6)


@pytest.mark.parametrize("where", ["singular", "touching", "identity_rotation"])
def test_gradients_finite_at_degenerate_points(lwr, where):
    params = jc.ControllerParams.paper(dtype=DTYPE)
    q = np.zeros(lwr.nj) if where == "singular" else np.asarray(lwr.q_home)
    # singular: the arm stretched straight (sigma_m = 0, repeated values); touching: a
    # sphere object placed so that the TCP sphere touches it exactly; identity_rotation:
    # the home pose with R_ref = R (the angular deviation's arccos at 1; jc.init's
    # default, so the other two start there too).
    p_tcp = np.asarray(jc.tcp_pose(lwr, jnp.asarray(q))[0])
    offset = [0.25, 0, 0] if where == "touching" else [10.0, 0, 0]
    ball = jc.geometry.Sphere(center=p_tcp + np.array(offset), radius=np.array(0.1))
    robot = lwr.with_objects((ball,))
    state = jc.init(robot, params, q)
    q0 = jnp.asarray(q, DTYPE)
    zero = jnp.zeros(6, DTYPE)
    for rule in ("paper", "ray"):
        config = jc.ControllerConfig(axis_distance=rule, singular_values=METHOD)
        g = _grad(params, robot, state, q0, zero, zero, config)
        for name, v in g.flat().items():
            assert np.all(np.isfinite(np.asarray(v))), f"{name} at {where}"


ANALYZE = """
[problem]
scenarios = 2
duration = 0.4
seed = 1
[problem.params]  # every threshold acts in these 0.4 s
m_th = 0.09
d_th = 0.25
eps = 0.3
dtheta_th = 0.01
dtheta_max = 0.5
T_deact = 0.05
[problem.generator]
p_local_only = 0.0
[loss]
tracking_transport = 20.0
base_jerk_transport = 0.5
[constraints]
base_travel_local = { max = 0.001 }
"""


@pytest.mark.skipif(
    not X64,
    reason="central differences need float64 (a float32 difference is round-off); the float64 pass runs it",
)
def test_analyze_matches_central_differences(tmp_path, capsys):
    """``jaxcollab analyze``'s table: jacfwd through the closed loop, every metric by
    every parameter, equals central differences; the CLI writes it and a heat map."""
    import json

    from jaxcollab import cli
    from jaxcollab.studies import analysis, study_file

    path = tmp_path / "study.toml"
    path.write_text(ANALYZE)
    assert cli.main(["analyze", str(path), "--out", str(tmp_path / "a")]) == 0
    ad = json.loads((tmp_path / "a.json").read_text())
    assert (tmp_path / "a.png").stat().st_size > 5000
    assert "p d metric / d p" in capsys.readouterr().out
    fd = analysis.central_differences(study_file.problem(study_file.load(path)))
    assert ad["metrics"] == fd["metrics"] and ad["params"] == fd["params"]
    assert len(ad["params"]) == 17 and "B[5]" in ad["params"]  # axis_tol: no derivative
    J, F = np.asarray(ad["jacobian"]), np.asarray(fd["jacobian"])
    scale = np.max(np.abs(F), axis=1, keepdims=True)  # per metric
    bad = np.abs(J - F) > 1e-4 * np.abs(F) + 1e-6 * scale
    where = [(ad["metrics"][i], ad["params"][j], J[i, j], F[i, j]) for i, j in np.argwhere(bad)]
    assert not where, where
    # The scenario exercises every threshold the study tunes (their columns are not 0).
    for name in ("m_th", "d_th", "eps", "dtheta_th", "B[0]"):
        j = ad["params"].index(name)
        assert np.any(np.abs(F[:, j]) > 1e-6 * scale[:, 0]), name
    assert "t_activation" not in ad["metrics"]  # piecewise constant: no row
    text = analysis.table(ad)
    assert text.splitlines()[0].split()[:2] == ["metric", "value"] and "m_th" in text
