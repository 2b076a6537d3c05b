"""`mimicbench clips list` and `mimicbench clips info` (CONTRACT.md)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from bench.clips import HumanMotion, find_clips, formats, load_clip
from bench.clips import demo as demo_clips
from bench.clips.catalog import identify
from bench.commands import emit
from bench.paths import clip_search_path


def clips_list(dirs: list[Path], as_json: bool) -> None:
    """Every clip on the search path, each verified / modified / unknown against the catalog (or demo)."""
    search = clip_search_path(dirs)
    files = find_clips(search)
    rows: list[dict[str, Any]] = []
    for path in files:
        found = identify(path)
        entry = found.entry
        demo = demo_clips.demo_info(path) if found.status == "demo" else None
        row: dict[str, Any] = {
            "path": str(path),
            "file": path.name,
            "format": formats.format_of(path).FORMAT,
            "status": found.status,
            "sha256": found.sha256,
            "id": entry.id if entry else path.stem,
            "description": entry.description if entry else demo.description if demo else None,
            "database": entry.database if entry else None,
            "licence": entry.licence if entry else None,
            "fps": entry.fps if entry else demo_clips.FPS if demo else None,
            "frames": entry.frames if entry else None,
        }
        fmt = formats.format_of(path)
        if hasattr(fmt, "sidecars"):  # e.g. an AMC's skeleton: "asf", "asf_status"
            found = fmt.sidecars(path)
            row[fmt.SIDECAR] = str(found[0]) if found else None
            row[f"{fmt.SIDECAR}_status"] = identify(found[0]).status if found else None
        rows.append(row)
    counts = {s: sum(r["status"] == s for r in rows) for s in ("verified", "modified", "unknown", "demo")}
    result = {
        "search_path": [str(p) for p in search] if search else [str(files[0].parent)] if files else [],
        "demo": not search,
        "clips": rows,
        "counts": counts,
    }
    emit(result, as_json, _list_text)


def _list_text(result: dict[str, Any]) -> str:
    lines = []
    if result["demo"]:
        lines.append("no --clips and no $MIMICBENCH_CLIPS: the generated demo clips (synthetic, not mocap)")
    width = max((len(r["file"]) for r in result["clips"]), default=10)
    for r in result["clips"]:
        extra = f"  (skeleton {Path(r['asf']).name}: {r['asf_status']})" if r.get("asf") else ""
        desc = r["description"] or ""
        lines.append(f"{r['status']:9s} {r['file']:{width}s}  {desc}{extra}")
    c = result["counts"]
    lines.append(
        f"{len(result['clips'])} clips: {c['verified']} verified, {c['modified']} modified, "
        f"{c['unknown']} unknown, {c['demo']} demo"
    )
    return "\n".join(lines)


def clip_info(file: Path, asf: Path | None = None, human: HumanMotion | None = None) -> dict[str, Any]:
    """The CONTRACT `clips info --json` object (duration_s = frames / fps, the span of the file)."""
    human = load_clip(file, asf) if human is None else human
    return {
        "path": str(file),
        "format": human.format,
        "skeleton_convention": human.convention,
        "frames": human.file_frames,  # every MOTION row / AMC frame as written
        "fps": human.fps,
        "duration_s": human.file_frames / human.fps,
        "joints": len(human.joint_names),
        "joint_names": list(human.joint_names),
        "units_to_m": human.units_to_m,
        "up_axis": human.up_axis,
    }


def clips_info(file: Path, asf: Path | None, as_json: bool) -> None:
    human = load_clip(file, asf)
    info = clip_info(file, asf, human)
    if as_json:
        emit(info, True)
        return
    rows = ", ".join(map(str, human.dropped_frames))
    dropped = f" (row {rows} dropped: synthetic T-pose)" if human.dropped_frames else ""
    lines = [
        f"path: {info['path']}",
        f"format: {info['format']}",
        f"skeleton convention: {info['skeleton_convention']}",
        f"frames: {info['frames']}{dropped}",
        f"fps: {info['fps']:g}",
        f"duration: {info['duration_s']:.2f} s",
        f"units: 1 file unit = {info['units_to_m']:.6g} m; up axis {info['up_axis']} (read as Z-up, facing +X)",
        f"joints ({info['joints']}): {', '.join(info['joint_names'])}",
        "canonical joints: " + ", ".join(f"{k}={v}" for k, v in human.canonical.items()),
    ]
    emit(info, False, lambda _: "\n".join(lines))
