import math

import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from gpijax.dynamics import error_step, tracking_error, unicycle_step, wrap_angle

finite = st.floats(-50, 50, allow_nan=False)


def test_unicycle_step_by_hand():
    x = np.array([1.0, 2.0, math.pi / 2])
    nxt = unicycle_step(x, np.array([0.8, -0.5]), 0.5)
    # p += 0.5*0.8*(cos 90°, sin 90°) = (0, 0.4); θ += 0.5*(-0.5)
    np.testing.assert_allclose(nxt, [1.0, 2.4, math.pi / 2 - 0.25], atol=1e-12)


def test_unicycle_wraps_across_pi():
    x = np.array([0.0, 0.0, 3.1])
    nxt = unicycle_step(x, np.array([0.0, 1.0]), 0.5)  # 3.6 rad -> 3.6 - 2π
    assert nxt[2] == pytest.approx(3.6 - 2 * math.pi)


def test_wrap_is_half_open():
    assert wrap_angle(math.pi) == pytest.approx(-math.pi)
    assert wrap_angle(-math.pi) == pytest.approx(-math.pi)
    assert wrap_angle(-1e-17) <= 0.0
    assert wrap_angle(np.array(-1e-17)) < math.pi


@given(finite)
def test_wrap_range_and_equivalence(a):
    w = float(wrap_angle(np.array(a)))
    assert -math.pi <= w < math.pi
    assert math.isclose(math.cos(w), math.cos(a), abs_tol=1e-9)
    assert math.isclose(math.sin(w), math.sin(a), abs_tol=1e-9)


def test_error_by_hand_with_wrap():
    x = np.array([1.0, 1.0, 3.0])
    r = np.array([0.5, 2.0, -3.0])  # θ - α = 6.0 -> 6 - 2π
    np.testing.assert_allclose(tracking_error(x, r), [0.5, -1.0, 6.0 - 2 * math.pi])


def test_error_step_by_hand():
    e = np.array([0.1, -0.2, 0.3])
    rk, rk1 = np.array([1.0, 0.0, 0.0]), np.array([1.2, 0.1, 0.2])
    u = np.array([0.6, 0.4])
    got = error_step(e, u, rk, rk1, 0.5)
    want = [0.1 + 0.3 * math.cos(0.3) - 0.2, -0.2 + 0.3 * math.sin(0.3) - 0.1, 0.3 + 0.2 - 0.2]
    np.testing.assert_allclose(got, want, atol=1e-12)


@given(
    finite, finite, st.floats(-3.1, 3.1), st.floats(0, 1), st.floats(-1, 1), st.floats(-3.1, 3.1)
)
def test_error_step_commutes_with_robot_step(px, py, th, v, w, alpha):
    """error(f(x, u), r_{k+1}) == g(e(x, r_k), u): the error dynamics are the robot's, seen from r."""
    rk = np.array([0.3, -0.7, alpha])
    rk1 = np.array([0.5, -0.4, wrap_angle(alpha + 0.3)])
    x = np.array([px, py, th])
    u = np.array([v, w])
    lhs = tracking_error(unicycle_step(x, u, 0.5), rk1)
    rhs = error_step(tracking_error(x, rk), u, rk, rk1, 0.5)
    np.testing.assert_allclose(np.cos(lhs[2]), np.cos(rhs[2]), atol=1e-9)
    np.testing.assert_allclose(lhs[:2], rhs[:2], atol=1e-9)


def _error_step_through_the_world(e, u, rk, rk1, dt):
    """The error step by hand, through the world frame: the robot at ``r_k + e``, one Euler step
    of the unicycle, its error against ``r_{k+1}`` (angle not wrapped)."""
    px, py, th = rk[0] + e[..., 0], rk[1] + e[..., 1], rk[2] + e[..., 2]
    v, w = u[..., 0], u[..., 1]
    px, py, th = px + dt * v * np.cos(th), py + dt * v * np.sin(th), th + dt * w
    return np.stack([px - rk1[0], py - rk1[1], th - rk1[2]], axis=-1)


def _assert_same_error(got, want, atol):
    """Same position error, and the same angle modulo 2π."""
    np.testing.assert_allclose(got[..., :2], want[..., :2], atol=atol)
    np.testing.assert_allclose(np.angle(np.exp(1j * (got[..., 2] - want[..., 2]))), 0.0, atol=atol)


def test_numpy_and_jax_agree():
    """Both array modules give the error step by hand (the world frame), wrapped to [-π, π)."""
    rng = np.random.default_rng(0)
    e = rng.normal(size=(50, 3))
    u = rng.uniform(0, 1, size=(50, 2))
    rk, rk1 = rng.normal(size=3), rng.normal(size=3)
    want = _error_step_through_the_world(e, u, rk, rk1, 0.5)
    a = error_step(e, u, rk, rk1, 0.5)
    b = np.asarray(
        error_step(jnp.asarray(e), jnp.asarray(u), jnp.asarray(rk), jnp.asarray(rk1), 0.5, xp=jnp)
    )
    for got, atol in ((a, 1e-12), (b, 1e-5)):
        _assert_same_error(got, want, atol)
        assert np.all((-math.pi <= got[:, 2]) & (got[:, 2] < math.pi))


def test_cec_casadi_model_is_the_package_error_dynamics():
    """The CEC's CasADi prediction is the robot's step seen from the reference (by hand, through
    the world frame), with the heading increment as the NLP gets it (wrapped), angle not wrapped."""
    import casadi as ca

    from cec.nlp import _error_step

    rng = np.random.default_rng(3)
    e, u, rk, rk1 = (ca.SX.sym(n, 3 if n != "u" else 2) for n in ("e", "u", "rk", "rk1"))
    da = ca.SX.sym("da")
    f = ca.Function("f", [e, u, rk, rk1, da], [_error_step(e, u, rk, rk1, rk[2], da, 0.5)])
    for _ in range(50):
        ev = rng.uniform(-2, 2, 3)
        uv = rng.uniform(-1, 1, 2)
        r0, r1 = rng.uniform(-3, 3, 3), rng.uniform(-3, 3, 3)
        dalpha = float(wrap_angle(r1[2] - r0[2]))
        got = np.asarray(f(ev, uv, r0, r1, dalpha)).ravel()
        want = _error_step_through_the_world(ev, uv, r0, r1, 0.5)
        _assert_same_error(got, want, 1e-12)
        # unwrapped: the angle moves by Δ ω − Δα, Δα wrapped, not by a multiple of 2π more
        assert got[2] == pytest.approx(ev[2] + 0.5 * uv[1] - dalpha, abs=1e-12)
