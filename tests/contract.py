"""CONTRACT.md field lists, stated once for the tests (independently of the implementation).

`replay --json` in CONTRACT order; `controller` and `self_penetration_max_m` join when the
controller seam and the self-collision figures land (issues 14, 16).
"""

REPLAY_KEYS = (
    "controller",
    "fell",
    "fall_time_s",
    "min_zmp_margin_m",
    "no_support_fraction",
    "zmp_outside_fraction",
    "max_torque_demand_ratio",
    "torque_saturation_fraction",
    "joint_rmse_rad",
    "hand_error_m",
    "self_collision_steps",
    "self_penetration_max_m",
    "success",
    "sim_time_s",
    "wall_time_s",
)
