"""`mimicbench retarget CLIP --robot R --method M [--out motion.npz] [--json] [--set K=V]...`."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from bench.commands import emit


def retarget(
    clip: Path,
    robot: str,
    method: str,
    out: Path | None,
    sets: list[str],
    asf: Path | None,
    as_json: bool,
    progress: bool = False,
) -> None:
    import contextlib

    from bench import progress as stages
    from bench.pipeline import retarget_clip, write_motion

    listening = stages.listening(stages.StderrLines(f"{clip.name} on {robot}, {method}")) if progress else None
    with listening or contextlib.nullcontext():
        run = retarget_clip(clip, robot, method, overrides=list(sets), asf=asf)
    if out is not None and run.result.motion is not None:
        write_motion(out, run)
    emit(run.record, as_json, _text)


def _text(rec: dict[str, Any]) -> str:
    def num(v: Any) -> str:
        return "-" if v is None else (f"{v:.4g}" if isinstance(v, float) else str(v))

    lines = [
        f"{rec['clip']} on {rec['robot']} with {rec['method']}: {rec['status']}"
        + (f" ({rec['error']})" if rec["error"] else ""),
        f"solve {num(rec['solve_time_s'])} s, {rec['iterations']} iterations; clip {num(rec['clip_duration_s'])} s, "
        f"motion {num(rec['motion_duration_s'])} s (x{num(rec['time_stretch'])})",
        "plan: " + ", ".join(f"{k} {num(v)}" for k, v in rec["plan"].items()),
        "fidelity: " + ", ".join(f"{k} {num(v)}" for k, v in rec["fidelity"].items()),
    ]
    return "\n".join(lines)
