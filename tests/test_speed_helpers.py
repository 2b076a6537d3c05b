"""The speed rewrites against the plain answers: unique_rows against np.unique, the replay's
self-contact pairs against the closed-form depth of two spheres."""

from __future__ import annotations

import mujoco
import numpy as np

from bench.metrics import unique_rows
from bench.selfcollision import replay_self_contact


def test_unique_rows_is_np_unique_on_repeating_rows() -> None:
    rng = np.random.default_rng(3)
    values = rng.integers(0, 3, size=(7, 4))
    key = values[rng.integers(0, 7, size=40).repeat(rng.integers(1, 6, size=40))]  # runs and recurrences
    first, inverse = unique_rows(key)
    _, f_ref, i_ref = np.unique(key, axis=0, return_index=True, return_inverse=True)
    np.testing.assert_array_equal(first, f_ref)
    np.testing.assert_array_equal(inverse, i_ref.reshape(-1))
    np.testing.assert_array_equal(key[first][inverse], key)
    assert unique_rows(key[:0])[0].size == 0


TWO_BALLS = """<mujoco><worldbody><geom name="floor" type="plane" size="5 5 .1"/>
<body name="a" pos="0 0 1"><joint name="ax" type="slide" axis="1 0 0"/><geom type="sphere" size="0.1"/></body>
<body name="b" pos="0.3 0 1"><geom type="sphere" size="0.15"/></body>
<body name="c" pos="0 0 0.05"><joint name="cz" type="slide" axis="0 0 1"/><geom type="sphere" size="0.1"/></body>
</worldbody></mujoco>"""


def test_replay_self_contact_finds_the_pair_and_its_depth() -> None:
    model = mujoco.MjModel.from_xml_string(TWO_BALLS)
    # ball a slides toward b: centres 0.3 - x apart, radii 0.1 + 0.15; c rests in the floor (not robot-robot)
    x = np.array([0.0, 0.06, 0.07, 0.0505])
    qpos = np.column_stack([x, np.zeros(4)])
    depth = np.maximum(0.25 - (0.3 - x), 0.0)
    found = (depth > 0).astype(int)
    out = replay_self_contact(model, qpos, found, -depth, "floor")
    assert out["self_contact_steps"] == 3
    assert out["self_contact_pairs"] == "a|b"  # the floor contact of c is not a self-contact
    np.testing.assert_allclose(out["self_penetration_max_m"], 0.02, atol=1e-12)
    assert out["self_contact_steps_over_1mm"] == 2  # 10 and 20 mm, not 0.5 mm


def test_replay_self_contact_is_scored_up_to_the_fall() -> None:
    """bench.replay.scoring: contacts after the fall index (a robot lying on its arm) add nothing."""
    from types import SimpleNamespace

    from bench.replay.scoring import _self_contact

    model = mujoco.MjModel.from_xml_string(TWO_BALLS)
    x = np.array([0.0, 0.06, 0.0, 0.07, 0.07])  # a touches b 10 mm deep at step 1, then 20 mm from step 3
    depth = np.maximum(0.25 - (0.3 - x), 0.0)
    tr = SimpleNamespace(qpos=np.column_stack([x, np.zeros(5)]), self_found=(depth > 0).astype(int), self_dist=-depth)
    rm = SimpleNamespace(model=model, layout=SimpleNamespace(floor_geom="floor"))
    whole, before = _self_contact(rm, tr, 5), _self_contact(rm, tr, 3)  # the robot fell at step 3
    assert (whole["self_contact_steps"], before["self_contact_steps"]) == (3, 1)
    np.testing.assert_allclose([whole["self_penetration_max_m"], before["self_penetration_max_m"]], [0.02, 0.01])
