"""Actions and their exact inverse: round trips, the domain limit, accumulation."""
import math

import numpy as np
import pytest
from scipy.special import lambertw

from facepolicy.contract import actions as A

BETA = 0.1


def random_displacements(rng, n, v, scale):
    return (rng.standard_normal((n, v, 3)) * scale).astype(np.float32)


@pytest.mark.parametrize("scale", [1e-6, 1e-3, 0.05, 0.17])
def test_round_trip_recovers_displacement(scale):
    # 0.17 * sqrt(150) ~ 2.1: close to the edge of the invertible range 1/sqrt(2 beta) ~ 2.24.
    rng = np.random.default_rng(0)
    d = random_displacements(rng, 20, 50, scale)
    eps = 1e3
    a = A.scale(d, eps, BETA)
    back = A.unscale(a, eps, BETA)
    np.testing.assert_allclose(back, d, rtol=2e-6, atol=1e-12)


def test_inverse_is_not_division_by_eps():
    # With large motions the adaptive factor matters: dividing by eps alone is visibly wrong.
    rng = np.random.default_rng(1)
    d = random_displacements(rng, 4, 10, 0.3)
    a = A.scale(d, 1.0, BETA)
    assert np.max(np.abs(a / 1.0 - d)) > 1e-2
    np.testing.assert_allclose(A.unscale(a, 1.0, BETA), d, rtol=1e-5, atol=1e-7)


def test_norm_solver_matches_lambert_w():
    beta = 0.7
    s = np.linspace(0, A.max_scaled_norm(beta) * 0.999, 200)
    # r e^{-beta r^2} = s  <=>  r^2 = -W0(-2 beta s^2) / (2 beta) on the principal branch.
    ref = np.sqrt(-np.real(lambertw(-2 * beta * s * s, 0)) / (2 * beta))
    np.testing.assert_allclose(A.solve_norm(s, beta), ref, rtol=1e-9, atol=1e-12)


def test_domain_limit_strict_raises_and_runtime_clamps():
    beta = BETA
    r_max = 1 / math.sqrt(2 * beta)
    v = 4
    # A frame whose ||a||/eps is 1 % above the maximum of r e^{-beta r^2}.
    a = np.ones((1, v, 3), np.float32)
    a *= A.max_scaled_norm(beta) * 1.01 / np.sqrt(a.size)
    with pytest.raises(A.ActionDomainError, match="no inverse"):
        A.unscale(a, 1.0, beta, strict=True)
    d = A.unscale(a, 1.0, beta, strict=False)
    assert np.all(np.isfinite(d))
    assert A.frame_norms(d)[0] == pytest.approx(r_max * 1.01, rel=1e-5)
    # Just inside the limit is still invertible and exact.
    inside = A.scale(np.full((1, v, 3), 0.99 * r_max / np.sqrt(v * 3), np.float32), 1.0, beta)
    np.testing.assert_allclose(A.frame_norms(A.unscale(inside, 1.0, beta)), 0.99 * r_max, rtol=1e-4)


def test_scale_refuses_displacements_past_the_invertible_range():
    d = np.full((2, 4, 3), 0.0, np.float32)
    d[1] = 1.0  # ||D|| = sqrt(12) > 1/sqrt(0.2)
    with pytest.raises(A.ActionDomainError, match=r"index \(1,\)"):
        A.scale(d, 1.0, BETA)


def test_accumulate_reproduces_trajectory_with_leak():
    rng = np.random.default_rng(2)
    template = rng.standard_normal((30, 3)).astype(np.float32) * 0.1
    traj = template + np.cumsum(rng.standard_normal((12, 30, 3)).astype(np.float32) * 1e-3, axis=0)
    for leak in (0.0, 0.05):
        a = A.actions_from_vertices(traj, template, 1e3, BETA, leak)
        rebuilt = A.accumulate(traj[0], a, template, 1e3, BETA, leak)
        np.testing.assert_allclose(rebuilt, traj[1:], atol=2e-6)


def test_leak_returns_state_to_template_under_zero_actions():
    template = np.zeros((5, 3), np.float32)
    start = np.full((5, 3), 0.01, np.float32)
    out = A.accumulate(start, np.zeros((150, 5, 3), np.float32), template, 1e3, BETA, leak=0.05)
    assert np.max(np.abs(out[-1])) < 0.01 * 0.95**149 * 1.01
    # Without the leak nothing pulls it back.
    still = A.accumulate(start, np.zeros((150, 5, 3), np.float32), template, 1e3, BETA, leak=0.0)
    np.testing.assert_allclose(still[-1], start)


def test_torch_inverse_matches_numpy_and_has_gradient():
    torch = pytest.importorskip("torch")
    rng = np.random.default_rng(3)
    d = random_displacements(rng, 6, 20, 0.2)  # ||D|| ~ 1.5: the adaptive factor is ~0.8
    a = A.scale(d, 10.0, BETA)
    at = torch.tensor(a, dtype=torch.float64, requires_grad=True)
    dt = A.unscale_torch(at, 10.0, BETA)
    np.testing.assert_allclose(dt.detach().numpy(), A.unscale(a, 10.0, BETA), rtol=1e-5, atol=1e-7)
    torch.autograd.gradcheck(lambda x: A.unscale_torch(x, 10.0, BETA), (at[:2, :3],))
    np.testing.assert_allclose(A.scale_torch(torch.tensor(d), 10.0, BETA).numpy(), a, rtol=1e-5)
