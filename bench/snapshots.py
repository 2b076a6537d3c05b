"""Offscreen MuJoCo snapshots of replays (the seed's Fig. 3), for the report.

    python -m bench.snapshots RUN_DIR CLIP ROBOT OUT.png

renders, for every run of CLIP on ROBOT in RUN_DIR that saved snapshot states (series/*.npz keys
`snap_times`, `snap_qpos`), one row of images. The report calls it in a child process with
MUJOCO_GL=egl (or the user's MUJOCO_GL), so a machine without a GL backend only loses the figure.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

WIDTH, HEIGHT = 320, 400


def render(run_dir: Path, clip: str, robot_name: str, out_png: Path) -> Path:
    from bench.results import read_table

    table = read_table(run_dir)
    part = table[(table["clip"].astype(str) == clip) & (table["robot"].astype(str) == robot_name)]
    runs = []
    for _, r in part.iterrows():
        rel = r.get("series_path")
        if isinstance(rel, str) and rel and (run_dir / rel).is_file():
            with np.load(run_dir / rel) as f:
                if "snap_qpos" in f.files:
                    runs.append((str(r["method"]), f["snap_times"].copy(), f["snap_qpos"].copy()))
    if not runs:
        raise RuntimeError(f"no snapshot states for {clip} on {robot_name}")
    return render_strip(robot_name, runs, f"Replay snapshots, {clip} on {robot_name} (MuJoCo)", out_png)


def render_strip(robot_name: str, runs: list, title: str, out_png: Path) -> Path:
    """One row of images per (label, times [n], qpos [n, nq]) in `runs`: the robot's replay model
    posed at each MuJoCo state, a camera following the pelvis."""
    # dm_control's Physics + MovableCamera: it picks the GL backend from MUJOCO_GL and owns the
    # rendering context (wrapping the mujoco.MjModel is needed with mujoco 4: from_model on the raw
    # binding fails with "'MjData' object has no attribute '_data'").
    from dm_control import mujoco as dm_mujoco
    from dm_control.mujoco import wrapper

    from bench.replay import replay_model
    from bench.results import write_atomic
    from bench.robots import load_robot

    physics = dm_mujoco.Physics.from_model(wrapper.MjModel(replay_model(load_robot(robot_name)).model))
    camera = dm_mujoco.MovableCamera(physics, HEIGHT, WIDTH)
    images = []
    for _, _, qpos in runs:
        row = []
        for q in qpos:
            with physics.reset_context():
                physics.data.qpos[:] = q
            camera.set_pose(
                lookat=np.array([q[0], q[1], 0.75 * max(q[2], 0.3)]),
                distance=2.2 * max(q[2], 0.5) + 0.8,
                azimuth=200.0,
                elevation=-12.0,
            )
            row.append(camera.render().copy())
        images.append(row)

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cols = max(len(r) for r in images)
    fig, axes = plt.subplots(len(runs), cols, figsize=(1.6 * cols, 2.1 * len(runs)), squeeze=False)
    for i, ((method, times, _), row) in enumerate(zip(runs, images, strict=True)):
        for j in range(cols):
            ax = axes[i][j]
            ax.axis("off")
            if j < len(row):
                ax.imshow(row[j])
                ax.set_title(f"{times[j]:.1f} s", fontsize=7)
        axes[i][0].text(-0.05, 0.5, method, transform=axes[i][0].transAxes, rotation=90, va="center", ha="right")
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    import io

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    write_atomic(out_png, buf.getvalue())
    return out_png


if __name__ == "__main__":
    run_dir, clip, robot, out = sys.argv[1:5]
    render(Path(run_dir), clip, robot, Path(out))
