"""`cart-table`: the seed paper's ZMP compensation (section VII, bench.balance): the legs move the
pelvis (cart-table model, at most 6 cm) so that the plan's ZMP stays 2 cm inside the soles, PD
plus inverse-dynamics feed-forward along those leg trajectories; the upper body as in `held`.
Open loop (the compensation is computed in advance from the plan).
"""

from __future__ import annotations

import numpy as np

from bench.planzmp import PlanZmp, hull_margin, plan_zmp
from bench.replay.controllers.base import Command, ControlSetup, register
from bench.replay.controllers.held import leg_control_is, open_loop_controls


class CartTable:
    name = "cart-table"
    description = "legs move the pelvis so the plan's ZMP stays in the soles (seed section VII), open loop"

    def __init__(self, leg_feedforward: bool = True):
        self.leg_feedforward = leg_feedforward

    def prepare(self, setup: ControlSetup) -> Command:
        from bench.balance import cart_table

        tl, coarse, scored = setup.timeline, setup.coarse, setup.scored
        dt = tl.dt
        if len(coarse) < 4:  # too short to plan a pelvis motion: the legs held
            pz = plan_zmp(setup.robot, scored * dt, tl.q[scored], tl.qd[scored], tl.qdd[scored])
            ctrl, held_ff = open_loop_controls(setup, None, self.leg_feedforward)
            return Command(
                ctrl, None, pz, {"balance": "none", "leg_control_is": leg_control_is(None, held_ff is not None)}
            )
        bp = cart_table(setup.robot, coarse * dt, tl.q[coarse], tl.qd[coarse], tl.qdd[coarse])
        legs = bp.sample(np.arange(tl.steps) * dt)
        ctrl, held_ff = open_loop_controls(setup, legs, self.leg_feedforward)
        inside = coarse >= min(tl.n_settle, tl.steps - 1)
        after = bp.zmp_after[inside]
        pz = PlanZmp(scored * dt, after, hull_margin(after, bp.support_hull))
        metrics = {
            "plan_zmp_before_balance_min_margin_m": float(hull_margin(bp.zmp_plan[inside], bp.support_hull).min()),
            "pelvis_shift_max_m": float(np.abs(bp.base_offset).max()),
            "balance": "cart-table",
            "leg_control_is": leg_control_is("cart-table", held_ff is not None),
        }
        return Command(ctrl, None, pz, metrics)


register(CartTable())
