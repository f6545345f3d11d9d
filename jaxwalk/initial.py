"""Near-gait initial states (PARAMETERS.md: a rigid-contact gait of set A at -1 deg)."""

from __future__ import annotations

import numpy as np

from jaxwalk.kinematics import lowest_points
from jaxwalk.params import WalkerParams
from jaxwalk.simulate import State, make_state

#: State right after heel strike of the rigid-contact set-A gait at -1 deg (PARAMETERS.md):
#: leg 1 has just struck and is in stance, leg 2 trails; x_h from the stance contact point.
RIGID_GAIT_GUESS = {
    "pin": (
        [-0.161559, 0.590044, 0.197397, -0.0000946, -0.376712, -0.006351],
        [0.679745, 0.104184, -8.521528, -10.121781, -0.079376, 1.316553],
    ),
    "fourbar": (
        [-0.160296, 0.590337, 0.195117, -0.0001636, -0.382458, -0.011751],
        [0.673370, 0.101207, -8.425926, -5.722713, -0.092366, 0.742418],
    ),
}


def static_penetration(p: WalkerParams) -> float:
    """Penetration [m] of one foot carrying the whole weight: (W cos|slope| / k_g)^(2/3)."""
    weight = float(p.M + 2 * (p.m_f + p.m_t)) * float(p.g) * np.cos(float(p.slope))
    return (weight / float(p.k_ground)) ** (2.0 / 3.0)


def initial_state(p: WalkerParams, knee: str, q=None, qd=None) -> State:
    """A state right after heel strike, stance foot (leg 1) resting at its static penetration.

    Args:
        p: parameters.
        knee: ``"pin"`` or ``"fourbar"``; selects the rigid-gait guess when ``q``/``qd`` are None.
        q, qd: optional state to use instead of the guess (only y_h is adjusted).
    Returns:
        :class:`~jaxwalk.simulate.State` at t = 0.
    """
    gq, gqd = RIGID_GAIT_GUESS[knee]
    q = np.array(gq if q is None else q, dtype=float)
    qd = np.array(gqd if qd is None else qd, dtype=float)
    q[0] -= float(lowest_points(q, p, knee)[0, 0])  # x measured from the stance contact point
    q[1] -= float(lowest_points(q, p, knee)[0, 1]) + static_penetration(p)
    return make_state(q, qd)
