"""`mimicbench replay FILE` and `mimicbench view RRD_OR_RUN_DIR`.

`replay` imports the motion (any format, bench.importers), replays it in MuJoCo on the robot
standing on the floor (bench.replay: PD + feed-forward within the torque limits, 1 kHz) and prints
the CONTRACT `replay --json` fields first, then the extras (per-joint torque figures, what the
torque and hand figures include, the import). `--rrd FILE` writes the rerun recording with the
human skeleton beside the robot when the clip can be found: `--clip FILE`, else the clip path
stored in the motion file's meta, else the motion's clip name on the clip search path.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

from bench.commands import emit
from bench.errors import BadInput
from bench.replayscore import CONTRACT_ORDER as CONTRACT_KEYS  # the one list of the CONTRACT replay fields


def replay(
    file: Path,
    robot: str | None,
    format: str,
    fps: float | None,
    rrd: Path | None,
    as_json: bool,
    balance: str = "none",
    clip: Path | None = None,
    controller: str | None = None,
) -> None:
    emit(replay_file(file, robot, format, fps, rrd, balance, clip=clip, controller=controller), as_json, _text)


def _import(file: Path, robot: str | None, format: str, fps: float | None) -> tuple[Any, dict[str, Any]]:
    from bench.importers import load_motion_file

    imported = load_motion_file(file, format=format, robot=robot, fps=fps)
    return imported.motion, imported.describe()


def find_clip(clip: str) -> Path | None:
    """The clip file a motion names (a path, or a clip id on the clip search path)."""
    if not clip:
        return None
    path = Path(clip)
    if path.is_file():
        return path
    try:
        from bench.clips import find_clips
        from bench.paths import clip_search_path

        for p in find_clips(clip_search_path()):
            if p.stem == path.stem or p.name == path.name:
                return p
    except Exception:  # noqa: BLE001 - the skeleton is a courtesy: no clip, no skeleton
        return None
    return None


def clip_of(motion: Any, clip: Path | None = None) -> Path | None:
    """The clip to draw beside a motion: `--clip`, else the clip path stored in the motion file's
    meta (bench.pipeline writes it) when that file exists, else the motion's clip name looked up
    on the clip search path."""
    if clip is not None:
        return Path(clip)
    stored = (getattr(motion, "meta", None) or {}).get("clip_path")
    if isinstance(stored, str) and stored and Path(stored).is_file():
        return Path(stored)
    return find_clip(motion.clip)


def _human(clip: Path | None, motion: Any) -> Any:
    """The HumanMotion to draw (None when no clip is found or it cannot be read, unless the
    user named it with --clip: then a bad clip is bad input)."""
    from bench.clips import load_clip

    path = clip_of(motion, clip)
    if path is None:
        return None
    try:
        return load_clip(path)
    except BadInput:
        if clip is not None:
            raise
        return None


def replay_file(
    file: Path,
    robot: str | None = None,
    format: str = "auto",
    fps: float | None = None,
    rrd: Path | None = None,
    balance: str = "none",
    clip: Path | None = None,
    controller: str | None = None,
) -> dict[str, Any]:
    from bench.replay import replay as run
    from bench.replay import resolve_controller
    from bench.robots import load_robot

    resolve_controller(controller, balance, True)  # a bad name is bad input before any work
    file = Path(file)
    motion, described = _import(file, robot, format, fps)
    name = robot or described.get("robot") or motion.robot
    if not name:
        raise BadInput("the motion names no robot: give --robot", file)
    rob = load_robot(name)
    human = None
    if clip is not None and not Path(clip).is_file():
        raise BadInput("no such clip file (--clip)", clip)
    if rrd is not None:
        human = _human(clip, motion)
    rrd_path = None if rrd is None else str(rrd)
    result = run(rob, motion, human=human, rrd_path=rrd_path, balance=balance, controller=controller)
    m = result.metrics
    out = {k: m[k] for k in CONTRACT_KEYS}
    out.update({k: v for k, v in m.items() if k not in out})
    out["rrd_path"] = result.rrd_path
    out["human_skeleton"] = None if human is None else str(human.path)
    out["import"] = described
    return out


def _text(obj: dict[str, Any]) -> str:
    def num(v: Any) -> str:
        return f"{v:.4g}" if isinstance(v, float) else str(v)

    lines = [f"replay of {obj['import'].get('file', '')} on {obj.get('robot', '')}"]
    lines += [f"  {k}: {num(obj[k])}" for k in CONTRACT_KEYS]
    if obj.get("fell"):
        lines.append(f"  fell: {obj.get('fall_reason') or '?'} at {num(obj.get('fall_time_s'))} s into the motion")
    worst = sorted(obj["max_torque_demand_ratio_per_joint"].items(), key=lambda kv: -kv[1])[:3]
    lines.append("  worst torque demand: " + ", ".join(f"{j} {r:.3g}" for j, r in worst))
    lines.append(f"  real-time factor: {obj['real_time_factor']:.1f}x")
    lines.append(f"  torque: {obj['torque_demand_is']}")
    lines.append(f"  hand error: {obj['hand_error_is']}")
    if obj.get("rrd_path"):
        lines.append(f"  recording: {obj['rrd_path']}  (mimicbench view {obj['rrd_path']})")
    return "\n".join(lines)


# --- view --------------------------------------------------------------------------------------
def recordings(path: Path) -> list[Path]:
    """The .rrd files a path stands for: the file itself, or every .rrd under a run directory."""
    path = Path(path)
    if path.is_file():
        if path.suffix != ".rrd":
            raise BadInput("not a rerun recording (.rrd)", path)
        return [path]
    if path.is_dir():
        found = sorted(p for p in path.rglob("*.rrd") if not p.name.startswith("."))  # not partial files
        if not found:
            raise BadInput("no .rrd recordings in this directory", path)
        return found
    raise BadInput("no such file or directory", path)


def has_display() -> bool:
    if sys.platform in ("darwin", "win32"):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def _rerun_command() -> list[str]:
    exe = shutil.which("rerun")
    return [exe] if exe else [sys.executable, "-m", "rerun"]


def view(path: Path) -> None:
    files = recordings(path)
    cmd = [*_rerun_command(), *map(str, files)]
    if has_display():
        subprocess.run(cmd, check=False)
        return
    names = " ".join(str(f) for f in files)
    sys.stdout.write(
        "No display here, so the viewer cannot open. Either:\n"
        f"  - on a machine with a display (and rerun-sdk 0.41): rerun {names}\n"
        f"  - or serve it to a browser from here: rerun --serve-web {names}\n"
        "    then open http://localhost:9090 (forward the ports 9090 and 9876 over ssh if remote:\n"
        "    ssh -L 9090:localhost:9090 -L 9876:localhost:9876 THIS_HOST)\n"
    )
