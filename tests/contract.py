"""CONTRACT.md field lists, stated once for the tests (independently of the implementation)."""

REPLAY_KEYS = (
    "controller",
    "fell",
    "min_zmp_margin_m",
    "zmp_outside_fraction",
    "max_torque_demand_ratio",
    "torque_saturation_fraction",
    "joint_rmse_rad",
    "hand_error_m",
    "self_collision_steps",
    "sim_time_s",
    "wall_time_s",
)
