"""The liquid as the integrator sees it: slosh rotor, nutation damping and c.m. lag from the World."""

from __future__ import annotations

import numpy as np

from ..model.dynamics import DynamicsParams
from ..model.inertia import damping_matrix, principal_axes
from .world import World


def dynamics_params(world: World) -> DynamicsParams:
    """Integrator parameters: rotor spring/damper from the slosh period and damping ratio."""
    J = np.asarray(world.inertia_kg_m2, float)
    u = world.slosh_axis if world.slosh_axis is not None else principal_axes(world.inertia_kg_m2).axes[:, 2]
    Is = world.slosh_inertia_kg_m2
    Jb = J - Is * np.outer(u, u)
    if Is > 0:
        # Relative rotor coordinate: effective inertia mu = Is*Jb_u/(Is + Jb_u).
        jbu = float(u @ Jb @ u)
        mu = Is * jbu / (Is + jbu)
        w_s = 2 * np.pi / world.slosh_period_s
        k, c = mu * w_s ** 2, 2 * world.slosh_damping_ratio * w_s * mu
    else:
        k = c = 0.0
    M = damping_matrix(J)
    k_nd = 1.0 / world.nutation_damping_time_s if world.nutation_damping_time_s > 0 else 0.0
    return DynamicsParams(J, np.linalg.inv(Jb), Is, k, c, u.copy(), k_nd, M, world.cm_lag_s)

