"""workflows/tumbling.py: the parallel-axis terms' sigma from the c.m.'s, in the weights of the J_r fit and the objects."""

from __future__ import annotations

import numpy as np

from streamest.workflows import tumbling as T

M_DEV, M_OBJ = 0.1, 0.35  # kg: the device and the proof body


def _throw(cm_m, cm_sigma_m, G, G_sigma) -> T.Throw:
    return T.Throw("x__proof_body__LOG", "x", "proof_body", np.asarray(cm_m, float), np.asarray(cm_sigma_m, float),
                   np.array([0.0, 0.0, -1.0]), np.zeros(3), np.asarray(G, float), {"GZ": 1.0},
                   G_sigma=np.asarray(G_sigma, float))


def test_the_parallel_axis_sigma_is_the_scatter_over_c_m_draws():
    c_dev = np.array([0.011, 0.0016, 0.009])
    t = _throw([0.014, -0.007, 0.025], [0.0015, 0.0016, 0.0117], np.diag([100.0, 80.0, 150.0]), np.ones((3, 3)))
    rng = np.random.default_rng(7)
    draws = t.cm_m + rng.standard_normal((20000, 3)) * t.cm_sigma_m
    terms = []
    for c in draws:  # object_inertia's two parallel-axis terms, as it computes them
        c_obj = ((M_DEV + M_OBJ) * c - M_DEV * c_dev) / M_OBJ
        terms.append(np.diag(M_DEV * T.pa(c_dev - c) + M_OBJ * T.pa(c_obj - c)))
    spread = np.std(terms, axis=0)
    # Exact for normal c.m. errors (the terms are quadratic in the c.m.): against 20000 draws, within
    # their own error (0.5 % of a sigma; 3 % allowed). To first order alone xx and yy came out 11 %
    # low here, with a 12 mm sigma against a 16 mm offset in z.
    np.testing.assert_allclose(T.pa_sigma_kg_m2(t, c_dev, M_DEV, M_OBJ), spread, rtol=0.03)


def test_an_element_the_c_m_leaves_unsure_does_not_pull_the_flywheel_s_inertia():
    # Proof-body throws whose zz gives J_r = 1.6e-6 exactly and whose xx and yy are 30 % off (a
    # slow throw turning about z, where the parallel-axis term is most of xx and yy). With a sure
    # c.m. the fit is pulled toward the bad elements; with the c.m. as unsure as the slow throws'
    # (12 mm in z) zz decides.
    j_r, c_dev = 1.6e-6, np.array([0.011, 0.0016, 0.009])
    J_pb = np.diag([1.68e-4, 1.30e-4, 2.45e-4])

    def throw(cm_sigma_m):
        cm = np.array([0.014, -0.007, 0.025])
        c_obj = ((M_DEV + M_OBJ) * cm - M_DEV * c_dev) / M_OBJ
        p = np.diag(M_DEV * T.pa(c_dev - cm) + M_OBJ * T.pa(c_obj - cm))
        g = (np.diag(J_pb) + p) / j_r * np.array([1.3, 1.3, 1.0])
        return _throw(cm, cm_sigma_m, np.diag(g), np.full((3, 3), 1.0))

    g_dev = np.zeros((3, 3))
    sure = T.calibrate_rotor([throw([1e-5] * 3)], g_dev, c_dev, M_DEV, M_OBJ, J_pb)
    unsure = T.calibrate_rotor([throw([0.0015, 0.0016, 0.0117])], g_dev, c_dev, M_DEV, M_OBJ, J_pb)
    assert sure < 0.9 * j_r
    assert abs(unsure / j_r - 1) < 0.01, unsure
