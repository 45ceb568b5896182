"""Sweeps: grids and samples, chunked and sharded evaluation equal to a plain loop,
files a notebook can open. (Bitwise the same on 1 and 4 devices, over two processes:
tests/test_multiprocess.py.)"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxcollab.studies import sweep

from helpers import DTYPE, X64, count_compilations


def test_grid_is_the_cartesian_product_first_name_slowest():
    g = sweep.grid(a=[1, 2], b=[10, 20, 30])
    np.testing.assert_array_equal(g["a"], [1, 1, 1, 2, 2, 2])
    np.testing.assert_array_equal(g["b"], [10, 20, 30, 10, 20, 30])
    with pytest.raises(ValueError, match="axis 'b' must be a non-empty 1-D list"):
        sweep.grid(a=[1], b=[])
    with pytest.raises(ValueError, match="at least one parameter axis"):
        sweep.grid()


def test_sample_is_reproducible_and_in_range():
    s = sweep.sample(3, 500, log=("b",), a=(0.1, 0.2), b=(1e-3, 1.0))
    assert s["a"].min() >= 0.1 and s["a"].max() <= 0.2
    assert s["b"].min() >= 1e-3 and np.median(s["b"]) < 0.1  # log-uniform: median 0.03
    np.testing.assert_array_equal(
        s["a"], sweep.sample(3, 500, log=("b",), a=(0.1, 0.2), b=(1e-3, 1.0))["a"]
    )
    with pytest.raises(ValueError, match="range of 'a'"):
        sweep.sample(0, 3, a=(1.0, 0.5))


def toy(values):
    """A small nonlinear function of two parameters with a scan inside."""
    x, y = values["x"], values["y"]
    c = jax.lax.scan(lambda c, _: (jnp.sin(c) * x + y, c), jnp.asarray(0.3, x.dtype), None, 20)[0]
    return {"f": c, "pair": jnp.stack([x * y, x - y])}


@pytest.mark.parametrize("chunk", [1, 4, 7, 100])
def test_run_equals_a_loop_whatever_the_chunk(chunk):
    points = {
        k: v.astype(DTYPE)
        for k, v in sweep.grid(x=np.linspace(0.1, 1, 5), y=[0.0, 0.5, 1.0]).items()
    }
    out = sweep.run(toy, points, chunk=chunk, progress=False)
    assert out["f"].shape == (15,) and out["pair"].shape == (15, 2)
    for i in range(15):
        ref = toy({k: jnp.asarray(v[i]) for k, v in points.items()})
        np.testing.assert_allclose(out["f"][i], ref["f"], rtol=1e-6 if not X64 else 1e-12)
        np.testing.assert_allclose(out["pair"][i], ref["pair"], rtol=1e-6 if not X64 else 1e-12)


def test_run_compiles_once_for_many_chunks():
    points = {k: v.astype(DTYPE) for k, v in sweep.grid(x=np.linspace(0.1, 1, 9), y=[0.2]).items()}
    sweep.run(toy, points, chunk=2, progress=False)  # warm
    with count_compilations() as n:
        sweep.run(toy, points, chunk=2, progress=False)
    assert n["n"] <= 1  # one program for all five chunks (jit caches across calls)


def test_save_load_and_heatmap(tmp_path):
    points = sweep.grid(x=np.linspace(0.1, 1, 4), y=[0.0, 0.5, 1.0])
    out = sweep.run(toy, {k: v.astype(DTYPE) for k, v in points.items()}, progress=False)
    path = sweep.save(tmp_path / "s", points, out, {"note": "test"})
    p2, r2, meta = sweep.load(path)
    np.testing.assert_array_equal(p2["x"], points["x"])
    np.testing.assert_array_equal(r2["pair"], out["pair"])
    assert meta == {"note": "test"}
    png = sweep.heatmap(tmp_path / "f.png", points, out["f"], x="x", y="y")
    assert png.stat().st_size > 5000
    with pytest.raises(ValueError, match="full grid"):
        sweep.heatmap(tmp_path / "g.png", points, out["f"][:5], x="x", y="y")


def test_near_best_reports_the_flat_set_and_what_does_not_matter():
    """A bowl in x, flat in y (within 1 %): x has a 1 % range, y does not matter."""
    g = sweep.grid(x=np.linspace(-1, 1, 21), y=np.linspace(0, 1, 5))
    loss = 1 + 0.5 * g["x"] ** 2 + 1e-3 * g["y"]
    flat = sweep.near_best(g, loss)
    assert flat["loss"] == 1 and flat["params"]["x"]["best"] == 0
    assert flat["params"]["x"]["matters"] and not flat["params"]["y"]["matters"]
    assert (flat["params"]["x"]["low"], flat["params"]["x"]["high"]) == pytest.approx((-0.1, 0.1))
    assert flat["within"] == 3 * 5  # x in {-0.1, 0, 0.1}, any y
    lines = sweep.describe(flat)
    assert lines[0].startswith("x: -0.1-0.1 within 1 %") and "y: does not matter" in lines[1]
    # Infeasible points are never the best, whatever their loss.
    feasible = g["x"] >= 0.5
    assert sweep.near_best(g, loss, feasible)["params"]["x"]["best"] == 0.5
    assert not sweep.near_best(g, loss, np.zeros_like(feasible))["feasible"]


def test_lines_scan_one_parameter_at_a_time():
    points, line = sweep.lines({"a": 1.0, "b": 2.0}, {"a": [0.5, 1.5], "b": [1.0, 2.0, 3.0]})
    np.testing.assert_array_equal(points["a"], [0.5, 1.5, 1.0, 1.0, 1.0])
    np.testing.assert_array_equal(points["b"], [2.0, 2.0, 1.0, 2.0, 3.0])
    assert list(line) == ["a", "a", "b", "b", "b"]
    loss = 1 + (points["a"] - 1) ** 2 + 1e-4 * points["b"]  # a matters; b does not
    flat = sweep.near_best(points, loss, line=line, best=1.0)
    assert flat["loss"] == 1.0  # the tuner's best, below every scan point
    assert flat["params"]["a"]["matters"] and not flat["params"]["b"]["matters"]


@pytest.mark.skipif(not X64, reason="float64 is the reference; the float64 pass runs both")
def test_a_sweep_in_float32_finds_what_float64_finds():
    """float32 and float64 sweeps of the study's objective agree to 1 % in the best
    loss, and their 1 % sets to one grid spacing in each parameter that matters."""
    from jaxcollab.studies import study_file, tuning

    flats = []
    for dtype in ("float32", "float64"):
        prob = tuning.reach_problem(
            dict(tracking_transport=20.0, base_jerk_transport=0.5),
            scenarios=2,
            duration=0.6,
            seed=1,
            dtype=dtype,
            generator=dict(p_local_only=0.0),
            constraints=dict(base_travel_local={"max": 1e-3}),
        )
        points = sweep.grid(m_th=np.linspace(0.05, 0.1, 6), d_th=np.linspace(0.1, 0.3, 5))
        res = sweep.run(study_file.evaluator(prob), points, data=prob.data, progress=False)
        flats.append(sweep.near_best(points, res["loss"], res["violation"] <= 0))
    f32, f64 = flats
    assert f32["loss"] == pytest.approx(f64["loss"], rel=1e-2)
    spacing = {"m_th": 0.01, "d_th": 0.05}
    assert any(p["matters"] for p in f64["params"].values()), f64
    for name, p in f64["params"].items():
        if p["matters"]:
            q = f32["params"][name]
            assert abs(q["low"] - p["low"]) <= spacing[name] + 1e-9, (name, p, q)
            assert abs(q["high"] - p["high"]) <= spacing[name] + 1e-9, (name, p, q)
