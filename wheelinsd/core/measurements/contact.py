"""The contact-point model (paper eq. 19-21): the velocity of the wheel's contact point with the
road is zero."""

from __future__ import annotations

import numpy as np

from wheelinsd.core.attitude import cross, skew
from wheelinsd.core.layout import ATTITUDE, GYRO_BIAS, GYRO_SCALE, N_STATES, VELOCITY
from wheelinsd.core.measurements import Epoch, ModelBase, Update
from wheelinsd.core.models import Model

_EYE3 = np.eye(3)


def contact_model(
    c_bn: np.ndarray, v_n: np.ndarray, w: np.ndarray, c_nv: np.ndarray,
    lever: np.ndarray, radius: float, std: np.ndarray,
) -> Model:
    """Eq. (19)-(21): the contact point's velocity in n is zero.

    The lever arm to the contact point is l + r C_n^b d, d the vehicle's down axis in n; on
    level ground that is the paper's l + r (0, sin(roll), cos(roll)) of eq. (20), and on a slope
    the point stays under the wheel centre perpendicular to the ground.
    """
    down = c_nv[2]
    lp = lever + radius * (c_bn.T @ down)
    w_n = c_bn @ w
    w_lp = c_bn @ np.array(cross(w.tolist(), lp.tolist()))
    z = v_n + w_lp
    H = np.zeros((3, N_STATES))
    H[:, VELOCITY] = _EYE3
    H[:, ATTITUDE] = skew(w_lp) - radius * skew(w_n) @ skew(down)
    lx = c_bn @ skew(lp)
    H[:, GYRO_BIAS] = -lx
    H[:, GYRO_SCALE] = -lx * w
    return z, H, (c_nv.T * (std * std)) @ c_nv  # C_v^n diag(std^2) C_n^v


class ContactModel(ModelBase):
    """`contact_model` at the epoch's last sample."""

    name = "contact"

    def measure(self, epoch: Epoch) -> Update:
        wh = self.wheel
        c_bn, w = epoch.c_bn, epoch.w
        z, H, R = contact_model(c_bn, epoch.v_n, w, epoch.c_nv, wh.lever, wh.radius, wh.std)
        # dz/dk: the contact point's arm r (1 + k) d turns with w: C (w x r d)
        arm = (wh.radius * (c_bn.T @ epoch.c_nv[2])).tolist()
        return Update(z, H, R, c_bn @ np.array(cross(w.tolist(), arm)))
