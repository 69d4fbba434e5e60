"""Eq. 20's regressors over the interval database, and the residual projector of Eq. 18.

The joint Eq. 20 fit itself is in global_fit.py (why there: see its docstring).
"""

from __future__ import annotations

import numpy as np

from ..model.error_model import regressors

RELEVANT_T = 3.0  # |coefficient / stderr| above this: a candidate regressor explains part of the residual


def eq20_design(T_degC: np.ndarray, Tb_degC: np.ndarray, hpt_bar: np.ndarray, a_p_m_s2: np.ndarray) -> np.ndarray:
    """Eq. 20's regressors per interval and accelerometer, (J, M, 5) (the model's one definition)."""
    return regressors(T_degC, Tb_degC[:, None], hpt_bar[:, None], a_p_m_s2)


def residual_projector(jacobian: np.ndarray | None) -> np.ndarray | None:
    """I - H H^+ for an interval's resolvable Eq. 18 Jacobian H (M, 5): what reaches its residual."""
    if jacobian is None:
        return None
    return np.eye(jacobian.shape[0]) - jacobian @ np.linalg.pinv(jacobian)
