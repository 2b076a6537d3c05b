"""The whole-body controller's centre-of-mass reference, made in advance from the plan.

A whole-body plan (methods/alm_zmp.py) gets the same reference, from its upper body: measured on
cmu_02_06 [0:4 s], its own centre of mass (pelvis and legs moved) as the reference tipped Talos and
G1 under wbc where this one, with the leg posture task following the plan's legs, kept both up.

The plan moves the upper body with the pelvis and legs at standing; its centre of mass c_plan and
its rigid-body ZMP p_plan follow (bench.planzmp). Where p_plan leaves the soles the reference
moves the centre of mass so that the cart-table ZMP p = c - (z_c / g) c'' of the moved centre of
mass comes `margin_m` inside (bench.balance: the same correction as the seed's section VII, but
applied to the centre of mass the controller tracks, not to a pelvis trajectory played open
loop). The ZMP step asked for is bounded (`max_zmp_step_m`) and the shift saturates smoothly at
`max_shift_m`: a plan whose ZMP is far outside keeps a reference the feet can support, and the
robot then shows whether it can follow. The plan is the robot's own: knowing it ahead (preview)
is what a real controller may do.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np
import pinocchio as pin
from scipy.interpolate import make_interp_spline

from bench.balance import cart_table_correction, zmp_target
from bench.planzmp import WholeBody


class ComReference(NamedTuple):
    times: np.ndarray  # [N] s, the coarse samples the reference was made at
    com: np.ndarray  # [N, 3] world
    shift: np.ndarray  # [N, 2] the horizontal shift from the plan's own centre of mass
    # [N, 2] the plan's rigid-body ZMP minus its point-mass (cart-table) ZMP: what the upper
    # body's angular momentum adds to the centre of pressure
    zmp_offset: np.ndarray

    def sample(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """c, c', c'' [len(t), 3] (cubic spline, clamped: at rest at both ends), zmp_offset [len(t), 2]."""
        t = np.clip(np.asarray(t, float), self.times[0], self.times[-1])
        if len(self.times) < 4:
            n = len(t)
            return np.tile(self.com[0], (n, 1)), np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, 2))
        s = make_interp_spline(self.times, self.com, k=3, bc_type="clamped")
        off = np.stack([np.interp(t, self.times, self.zmp_offset[:, i]) for i in range(2)], axis=1)
        return s(t), s.derivative(1)(t), s.derivative(2)(t), off


def com_reference(
    robot: Any,
    times: np.ndarray,
    q_up: np.ndarray,
    qd_up: np.ndarray,
    qdd_up: np.ndarray,
    margin_m: float = 0.02,
    max_shift_m: float = 0.08,
    max_zmp_step_m: float = 0.3,
) -> ComReference:
    """The reference at `times` (evenly spaced) for the upper-body plan q, qd, qdd [N, J]."""
    times = np.asarray(times, float)
    wb = WholeBody(robot)
    model, data = wb.model, wb.data
    com = np.empty((len(times), 3))
    q = wb.q0.copy()
    for k, qk in enumerate(q_up):
        q[wb.upper_q] = qk
        com[k] = pin.centerOfMass(model, data, q)
    if len(times) < 4:
        return ComReference(times, com, np.zeros((len(times), 2)), np.zeros((len(times), 2)))
    zmp = wb.zmp(q_up, qd_up, qdd_up)
    height = wb.com_height()
    gravity = float(np.linalg.norm(model.gravity.linear))  # the model's, as bench.balance
    cdd = make_interp_spline(times, com, k=3, bc_type="clamped").derivative(2)(times)
    offset = np.nan_to_num(zmp - (com[:, :2] - height / gravity * cdd[:, :2]))
    dp = np.nan_to_num(zmp_target(zmp, wb.support_hull(), margin_m) - zmp)  # no support: nothing to move
    norm = np.linalg.norm(dp, axis=1, keepdims=True)
    dp *= np.minimum(1.0, max_zmp_step_m / np.maximum(norm, 1e-12))
    raw = cart_table_correction(dp, float(times[1] - times[0]), height, gravity)
    shift = max_shift_m * np.tanh(raw / max_shift_m)
    com[:, :2] += shift
    return ComReference(times, com, shift, offset)
