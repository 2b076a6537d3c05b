"""Stand-in job functions and a stand-in method for the runner tests (no tests here).

The job's behaviour follows its clip name: `ok*` returns metrics computed from the job, `crash*`
kills its own process, `hang*` sleeps forever, `raise*` raises. `FAKE_SLEEP_S` makes each run
take that long; `FAKE_LOG` names a file that gets one line per execution.
"""

from __future__ import annotations

import dataclasses
import hashlib
import os
import signal
import sys
import time
import types

from bench.errors import BadInput


def fake_execute(job) -> dict:
    log = os.environ.get("FAKE_LOG")
    if log:
        with open(log, "a") as f:
            f.write(f"{job.run_key} {job.clip} {job.robot} {job.label}\n")
    time.sleep(float(os.environ.get("FAKE_SLEEP_S", "0")))
    name = job.clip
    if name.startswith("crash"):
        os.kill(os.getpid(), signal.SIGSEGV)
    if name.startswith("exit"):
        os._exit(3)
    if name.startswith("hang"):
        time.sleep(10_000)
    if name.startswith("raise"):
        raise RuntimeError("solver exploded\n  at iteration 7")
    if name.startswith("bad"):
        raise BadInput("frame 12 has 3 values, expected 96", job.clip_path, 40)
    with open(job.clip_path, "rb") as f:
        digest = hashlib.sha256(f.read() + job.robot.encode() + job.label.encode()).digest()
    x = digest[0] / 255.0
    return {
        "status": "infeasible" if digest[1] < 40 else "ok",
        "solve_time_s": 0.01 + x,
        "iterations": int(digest[2]),
        "time_stretch": 1.0 + x,
        "plan_max_torque_ratio": 0.5 + 2 * x,
        "plan_max_velocity_ratio": 0.2 + x,
        "fidelity_keypoint_rmse_m": 0.01 * digest[3] / 255,
        "sim_fell": bool(digest[4] % 2),
        "sim_min_zmp_margin_m": 0.05 - 0.1 * x,
        "sim_joint_rmse_rad": 0.1 * x,
        "sim_wall_time_s": 0.001,
    }


@dataclasses.dataclass
class FakeConfig:
    gain: float = 1.0
    steps: int = 3


class _FakeMethod:
    name = "fake"
    description = "stand-in method for runner tests"
    tags = ()
    Config = FakeConfig

    def retarget(self, problem, config):  # never called: the fake job function stands in
        raise NotImplementedError


def register_fake_method() -> None:
    """Make `methods.get("fake")` find the stand-in method."""
    module = types.ModuleType("methods.fake")
    module.METHOD = _FakeMethod()
    sys.modules["methods.fake"] = module


WINDOW_S = 2.0  # of the clip, for the determinism test: long enough to load the solvers


def retarget_window(job) -> dict:
    """A real retarget of the clip's first WINDOW_S seconds (no replay): status, the plan figures
    and a hash of the motion's samples at its frame times."""
    import numpy as np

    from bench.clips import load_clip
    from bench.pipeline import retarget_human

    human = load_clip(job.clip_path).window(0.0, WINDOW_S)
    run = retarget_human(human, job.robot, job.method, dict(job.overrides))
    motion = run.result.motion
    s = motion.sample(np.asarray(motion.frame_times, dtype=float))
    q = np.ascontiguousarray(np.concatenate([s.q, s.qd, s.qdd], axis=1))
    row = {"status": run.result.status, "q_sha256": hashlib.sha256(q.tobytes()).hexdigest()}
    row.update({f"plan_{k}": v for k, v in run.record["plan"].items()})
    return row


def fake_execute_files(job) -> dict:
    """fake_execute that also writes a file under the run folder (as a real job writes its motion)
    and says which Ray node ran it."""
    row = fake_execute(job)
    rel = f"motions/{job.stem}.txt"
    path = os.path.join(job.out_dir, rel)
    os.makedirs(os.path.dirname(path), exist_ok=True)
    with open(job.clip_path, "rb") as f, open(path, "w") as out:
        out.write(hashlib.sha256(f.read()).hexdigest())
    row["motion_path"] = rel
    try:
        import ray

        row["node"] = ray.get_runtime_context().get_node_id() if ray.is_initialized() else "local"
    except ImportError:
        row["node"] = "local"
    return row
