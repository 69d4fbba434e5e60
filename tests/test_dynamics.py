"""Euler's equations: invariants, nutation frequency, and the analytic solution (Eqs. 5-8)."""

from __future__ import annotations

import numpy as np
import pytest

from streamest.model import analytic
from streamest.model.inertia import nutation_rate, principal_axes
from streamest.model.rigid_body import angular_momentum, kinetic_energy
from streamest.model.dynamics import Dynamics
from streamest.sim.liquid import dynamics_params

FS = 30.0


def rigid_run(world, rate0, seconds, torque=np.zeros(3)):
    """Integrate the rigid body (liquid frozen) at 30 Hz from rate0 (tank axes) under a constant torque."""
    dyn = Dynamics(dynamics_params(world).rigid(), 1.0 / FS)
    dyn.reset(np.asarray(rate0, float))
    n = int(seconds * FS)
    tau = np.broadcast_to(torque, (n, 3))
    x, _, _ = dyn.run(tau, tau)
    return np.vstack([rate0, x[:, 0:3]])[: n + 1]  # node 0 .. n


def test_torque_free_invariants_over_one_hour(world):
    J = world.inertia_kg_m2
    p = principal_axes(J)
    rate0 = p.axes @ np.array([3e-3, -2e-3, 0.2])
    w = rigid_run(world, rate0, 3600)
    E = kinetic_energy(J, w)
    H = np.linalg.norm(angular_momentum(J, w), axis=1)
    # The implicit midpoint rule keeps both quadratic invariants up to round-off; 1e-9 is the brief's bound.
    assert np.max(np.abs(E / E[0] - 1)) < 1e-9
    assert np.max(np.abs(H / H[0] - 1)) < 1e-9


def test_nutation_frequency_matches_theory(world):
    J = world.inertia_kg_m2
    p = principal_axes(J)
    W0 = 0.2
    rate0 = p.axes @ np.array([2e-3, 0.0, W0])
    w = rigid_run(world, rate0, 3600)
    w1 = (w @ p.axes)[:, 0]  # principal e1 component
    # Frequency from the upward zero crossings (linear interpolation), averaged over ~40 cycles.
    i = np.flatnonzero((w1[:-1] < 0) & (w1[1:] >= 0))
    t_cross = (i + w1[i] / (w1[i] - w1[i + 1])) / FS
    measured = 2 * np.pi * (len(t_cross) - 1) / (t_cross[-1] - t_cross[0])
    theory = nutation_rate(p.A, p.B, p.C, W0)
    assert len(t_cross) > 30
    # The 0.1 % bound also covers the amplitude dependence of the nonlinear frequency, O((2e-3/0.2)^2).
    assert abs(measured / theory - 1) < 1e-3, (measured, theory)


@pytest.mark.parametrize("W0", [-0.16, 0.2])
@pytest.mark.parametrize("torque_principal, rel_tol", [
    ([1.19e-3, 0.48e-3, -0.0069e-3], 0.005),  # the paper's case-1 torque
    ([1e-3, -0.5e-3, 0.0], 0.005),
    ([0.0, 0.0, 0.01], 0.005),                # axial: Omega3 exact, the phase follows u = t + a t^2
    ([0.01, -0.006, 0.0], 0.05),              # transverse O(0.01 N m): second-order terms show
])
def test_analytic_solution_agrees_with_integration(world, W0, torque_principal, rel_tol):
    """Eqs. 5-6 against the integrated Euler equations over a 150 s interval (the paper's shortest)."""
    J = world.inertia_kg_m2
    p = principal_axes(J)
    w0_p = np.array([2e-3, 1e-3, W0])
    tau_p = np.array(torque_principal)
    w = rigid_run(world, p.axes @ w0_p, 150, torque=p.axes @ tau_p) @ p.axes
    t = np.arange(len(w)) / FS
    k = analytic.coefficients(p.A, p.B, p.C, w0_p, tau_p)
    err = np.abs(analytic.rates(t, k) - w).max()
    excursion = np.abs(w - w[0]).max()
    # The linearisation error grows as the square of the transverse torque: for the operational
    # torques (1e-3 N m) it stays below 3e-5 rad/s, a sixteenth of the gyro noise.
    assert err < rel_tol * excursion, (err, excursion)
    if np.abs(tau_p[:2]).max() <= 1.2e-3:
        assert err < 3e-5
    # Eq. 7 gives back the torque from the coefficients.
    np.testing.assert_allclose(analytic.torque_from_coefficients(p.A, p.B, p.C, k), tau_p, atol=1e-9)


def test_mean_rates_over_whole_cycles(world):
    """Eq. 8: the mean of Eq. 5 over N nutation cycles, to first order in a*T."""
    p = principal_axes(world.inertia_kg_m2)
    rate0 = np.array([3e-3, -1e-3, 0.2])
    k = analytic.coefficients(p.A, p.B, p.C, rate0, np.array([1.19e-3, 0.48e-3, -0.0069e-3]))
    cycles = 5
    t = np.linspace(0, 2 * np.pi * cycles / abs(k.n), 200001)
    numeric = np.trapezoid(analytic.rates(t, k), t, axis=0) / t[-1]
    # What Eq. 8 drops: the nu modulation no longer averages out exactly when the phase runs at
    # n (1 + 2 a t); its residue is of order |a T| times the nutation amplitude.
    tol = 2 * abs(k.a * t[-1]) * np.abs(rate0[:2]).max() + 1e-12
    np.testing.assert_allclose(analytic.mean_rates(k, cycles), numeric, atol=tol)


def test_nutation_damps_and_slosh_settles(world):
    """With the liquid, transverse rates decay with the configured time constant."""
    p = principal_axes(world.inertia_kg_m2)
    params = dynamics_params(world)
    dyn = Dynamics(params, 1.0 / FS)
    dyn.reset(p.axes @ np.array([3e-3, 0.0, 0.2]))
    n = int(3600 * FS)
    z = np.zeros((n, 3))
    x, _, _ = dyn.run(z, z)
    wp = x[:, 0:3] @ p.axes
    amp = np.hypot(wp[:, 0] / np.sqrt(p.B * (p.C - p.B)), wp[:, 1] / np.sqrt(p.A * (p.C - p.A)))
    head, tail = amp[: int(300 * FS)].mean(), amp[-int(300 * FS):].mean()
    decay_s = (3600 - 300) / np.log(head / tail)
    assert decay_s == pytest.approx(world.nutation_damping_time_s, rel=0.05)


def test_inertia_regressor_is_eulers_left_side():
    """A(Omega, Omega') p = J Omega' + Omega x (J Omega) for J's six elements p (the batch throw fit's form)."""
    import numpy as np

    from streamest.model.rigid_body import inertia_from_elements, inertia_regressor

    rng = np.random.default_rng(5)
    p = np.array([7.5e-5, 2.2e-5, 8.8e-5, -1.7e-6, 1.1e-6, 6.8e-6])
    J = inertia_from_elements(p)
    w, wd = rng.normal(0, 10, (20, 3)), rng.normal(0, 100, (20, 3))
    lhs = wd @ J.T + np.cross(w, w @ J.T)
    np.testing.assert_allclose(inertia_regressor(w, wd) @ p, lhs, rtol=1e-12, atol=1e-18)
