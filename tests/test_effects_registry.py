"""The effect plug-ins: each module of streamest/effects/ is found, checked, and carried by every
stage from its one term function; the EKF's generated terms are what the registry gives."""

from __future__ import annotations

import numpy as np
import pytest

from streamest import effects as fx
from streamest.effects import codegen
from streamest.effects.base import Effect, check


def test_every_module_is_one_registered_effect():
    import pkgutil

    import streamest.effects as package

    modules = {i.name for i in pkgutil.iter_modules(package.__path__)} - {"base", "registry", "geometry", "codegen", "compiled", "traced"}
    assert modules == set(fx.REGISTRY)
    for e in fx.REGISTRY.values():
        assert e.signals and set(e.signals) <= set(fx.STATE_SIGNALS) | set(fx.TELEMETRY_SIGNALS)


def test_generated_terms_are_up_to_date():
    # PX4 EKF2's rule: the generated derivatives are committed, and regenerating them from the
    # one model changes nothing. Run python -m streamest.effects.codegen after changing a term.
    pytest.importorskip("sympy")
    assert codegen.TARGET.read_text() == codegen.generate()


def test_generated_derivatives_match_finite_differences():
    # The generated partials against central differences of the terms themselves (numpy).
    from streamest.effects import compiled as gen

    rng = np.random.default_rng(4)
    for kind, name in enumerate(gen.ACCEL_KINDS):
        e = fx.get(name)
        for a, c in rng.normal(0, 0.05, (5, 2)):
            val = {"reading_m_s2": a, "force_along_m_s2": c}
            g, ga, gc = gen.accel_term(kind, a, c)
            assert g == pytest.approx(float(e.term(**{s: val[s] for s in e.signals})), rel=1e-12, abs=1e-300)
            for key, d in (("reading_m_s2", ga), ("force_along_m_s2", gc)):
                h = 1e-6
                up, dn = dict(val), dict(val)
                up[key] += h
                dn[key] -= h
                num = (e.term(**{s: up[s] for s in e.signals}) - e.term(**{s: dn[s] for s in e.signals})) / (2 * h)
                assert d == pytest.approx(float(num), rel=1e-6, abs=1e-9)
    for kind, name in enumerate(gen.GYRO_KINDS):
        e = fx.get(name)
        w = np.array([[0.01, 0.3, -0.02]])  # one instant's tank-axis rate, as the simulator's (N, 3)
        for a in range(3):
            g, *dg = gen.gyro_term(kind, a, *w[0])
            assert g == pytest.approx(float(np.asarray(e.term(rate_rad_s=w))[0, a]), rel=1e-12)
            for j in range(3):
                dw = np.zeros((1, 3))
                dw[0, j] = 1e-6
                num = (np.asarray(e.term(rate_rad_s=w + dw))[0, a] - np.asarray(e.term(rate_rad_s=w - dw))[0, a]) / 2e-6
                assert dg[j] == pytest.approx(float(num), rel=1e-6, abs=1e-9)
    for kind, name in enumerate(gen.TORQUE_KINDS):
        e = fx.get(name)
        w = np.array([0.01, 0.3, -0.02])
        g, dg = np.empty(3), np.empty((3, 3))
        gen.torque_term(kind, w, g, dg)
        np.testing.assert_allclose(g, np.asarray(e.term(rate_rad_s=w), float), rtol=1e-12)
        for j in range(3):
            dw = np.zeros(3)
            dw[j] = 1e-6
            num = (np.asarray(e.term(rate_rad_s=w + dw), float) - np.asarray(e.term(rate_rad_s=w - dw), float)) / 2e-6
            np.testing.assert_allclose(dg[:, j], num, rtol=1e-6, atol=1e-12)


def test_a_declaration_the_stages_cannot_carry_is_refused():
    bad = [
        (Effect("x", "accel", "1", 1.0, "", lambda spin_phase: spin_phase), "unknown signal"),
        (Effect("x", "accel", "1", 1.0, "", lambda force_along_m_s2: force_along_m_s2), "needs a direction"),
        (Effect("x", "gyro", "1", 1.0, "", lambda reading_m_s2: reading_m_s2), "cannot use accelerometer"),
        (Effect("x", "accel", "1", 1.0, "", lambda reading_m_s2, hpt_bar: reading_m_s2 * hpt_bar), "telemetry"),
        (Effect("x", "sun", "1", 1.0, "", lambda hpt_bar: hpt_bar), "unknown target"),
    ]
    for effect, message in bad:
        with pytest.raises(ValueError, match=message):
            check(effect)


def test_one_term_serves_the_simulator_and_the_batch(body):
    # The same function, evaluated on a stage's signals: a telemetry term broadcasts per sensor,
    # a term of the specific force projects it on the effect's own direction.
    n = 4
    rng = np.random.default_rng(0)
    V = 28.0 + rng.normal(0, 0.5, (n, 1))
    f = rng.normal(0, 0.1, (n, body.n_accel, 3))
    ctx = fx.EffectContext(bus_voltage_V=V, bus_voltage_nominal_V=body.bus_nominal_V)
    got = fx.apply([fx.EffectSpec("accel_bias_bus_voltage", 2.0)], "accel", ctx, body.accel_names, (n, body.n_accel))
    np.testing.assert_allclose(got, 2.0 * np.repeat(V - 28.0, body.n_accel, 1))
    S = body.stack("direction")
    P = fx.tilt_directions(S)
    got = fx.apply([fx.EffectSpec("accel_misalignment", 1e-3, "X3")], "accel", ctx, body.accel_names,
                   (n, body.n_accel), S, lambda: f)
    want = np.zeros((n, body.n_accel))
    j = body.accel_names.index("X3")
    want[:, j] = 1e-3 * f[:, j] @ P[j]
    np.testing.assert_allclose(got, want)
    with pytest.raises(fx.SignalError, match="bus_voltage_V"):
        fx.get("accel_bias_bus_voltage").regressor(fx.EffectContext(hpt_bar=V))
