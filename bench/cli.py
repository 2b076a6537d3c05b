"""The `mimicbench` command (CONTRACT.md): argument parsing only; bodies live in bench.commands."""

from __future__ import annotations

import os
import sys
import traceback
from enum import StrEnum
from pathlib import Path
from typing import Annotated

import typer
from typer.exceptions import TyperException

from bench.errors import BadInput

app = typer.Typer(
    name="mimicbench",
    help="Benchmark how well humanoid robots imitate human motion capture within their limits.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
clips_app = typer.Typer(help="Mocap clips: list the search path, inspect one file.", no_args_is_help=True)
robots_app = typer.Typer(help="Robot models: list them, check Pinocchio against MuJoCo.", no_args_is_help=True)
methods_app = typer.Typer(help="Retargeting methods.", no_args_is_help=True)
app.add_typer(clips_app, name="clips")
app.add_typer(robots_app, name="robots")
app.add_typer(methods_app, name="methods")

JsonOpt = Annotated[bool, typer.Option("--json", help="Print one JSON object on stdout.")]
ProgressOpt = Annotated[
    bool, typer.Option("--progress", help="Stage lines on stderr even with --json (they are on without it).")
]
ClipsOpt = Annotated[
    list[Path] | None,
    typer.Option("--clips", help="Clip directory (repeatable). Default: $MIMICBENCH_CLIPS, else demo clips."),
]


# a plain name, not a list of choices: the importers are a table (bench.importers) that may grow,
# and an unknown name is bad input there ("unknown format ... (formats: auto, ...)", exit 2)
FormatOpt = Annotated[
    str,
    typer.Option("--format", help="Motion file format: auto, or an importer's (npz, gmr, csv, mjlab, ...)."),
]


class Balance(StrEnum):
    none = "none"
    cart_table = "cart-table"


class By(StrEnum):
    method = "method"
    robot = "robot"
    clip = "clip"
    controller = "controller"


class TableFormat(StrEnum):
    md = "md"
    csv = "csv"
    json = "json"


class Backend(StrEnum):
    local = "local"
    ray = "ray"


@app.callback()
def _root(
    debug: Annotated[bool, typer.Option("--debug", help="Show tracebacks on errors.")] = False,
) -> None:
    if debug:
        os.environ["MIMICBENCH_DEBUG"] = "1"


@clips_app.command("list")
def clips_list(clips: ClipsOpt = None, json: JsonOpt = False) -> None:
    """List the clips on the search path, each verified against the catalog or unknown."""
    from bench.commands.clips import clips_list as run

    run(clips or [], json)


@clips_app.command("info")
def clips_info(
    file: Path,
    asf: Annotated[Path | None, typer.Option("--asf", help="ASF skeleton for an AMC file.")] = None,
    json: JsonOpt = False,
) -> None:
    """Read one clip and describe it."""
    from bench.commands.clips import clips_info as run

    run(file, asf, json)


@robots_app.command("list")
def robots_list(json: JsonOpt = False) -> None:
    """List the robots (one TOML each in robots/)."""
    from bench.commands.robots import robots_list as run

    run(json)


@robots_app.command("check")
def robots_check(name: str, json: JsonOpt = False) -> None:
    """Compare the Pinocchio and MuJoCo models of a robot, and check that it stands."""
    from bench.commands.robots import robots_check as run

    run(name, json)


@methods_app.command("list")
def methods_list(json: JsonOpt = False) -> None:
    """List the retargeting methods and their settings."""
    from bench.commands.methods import methods_list as run

    run(json)


@app.command()
def retarget(
    clip: Path,
    robot: Annotated[str, typer.Option("--robot", help="Robot name.")],
    method: Annotated[str, typer.Option("--method", help="Method name.")],
    out: Annotated[Path | None, typer.Option("--out", help="Write the motion .npz here.")] = None,
    set_: Annotated[list[str] | None, typer.Option("--set", help="Method setting KEY=VALUE (repeatable).")] = None,
    asf: Annotated[Path | None, typer.Option("--asf", help="ASF skeleton for an AMC clip.")] = None,
    json: JsonOpt = False,
    show_progress: ProgressOpt = False,
) -> None:
    """Retarget one clip to one robot with one method, and check the plan."""
    from bench.commands.retarget import retarget as run

    run(clip, robot, method, out, set_ or [], asf, json, progress=show_progress or not json)


@app.command()
def replay(
    file: Path,
    robot: Annotated[str | None, typer.Option("--robot", help="Robot (default: from the file).")] = None,
    format: FormatOpt = "auto",
    fps: Annotated[float | None, typer.Option("--fps", help="Frame rate of a CSV/GMR file.")] = None,
    rrd: Annotated[Path | None, typer.Option("--rrd", help="Write a rerun recording here.")] = None,
    balance: Annotated[
        Balance, typer.Option("--balance", help="Old spelling: --balance cart-table is --controller cart-table.")
    ] = Balance.none,
    clip: Annotated[
        Path | None, typer.Option("--clip", help="The clip to draw beside the robot (default: the motion's own).")
    ] = None,
    controller: Annotated[
        str | None, typer.Option("--controller", help="Replay controller: held (default), cart-table or wbc.")
    ] = None,
    json: JsonOpt = False,
) -> None:
    """Replay a motion in MuJoCo under a controller within the torque limits, and score it."""
    from bench.commands.replay import replay as run

    run(file, robot, format, fps, rrd, json, balance.value, clip=clip, controller=controller)


@app.command()
def check(
    file: Path,
    robot: Annotated[str | None, typer.Option("--robot", help="Robot (default: from the file).")] = None,
    format: FormatOpt = "auto",
    fps: Annotated[float | None, typer.Option("--fps", help="Frame rate of a CSV/GMR file.")] = None,
    json: JsonOpt = False,
) -> None:
    """The independent 1 kHz plan check of a motion file (torque, velocity, position limits)."""
    from bench.commands.check import check as run

    run(file, robot, format, fps, json)


@app.command()
def run(
    suite: Annotated[str, typer.Option("--suite", help="Suite name or TOML file.")] = "default",
    clips: ClipsOpt = None,
    robots: Annotated[str | None, typer.Option("--robots", help="Comma-separated robots.")] = None,
    methods: Annotated[str | None, typer.Option("--methods", help="Comma-separated methods.")] = None,
    out: Annotated[Path, typer.Option("--out", help="Run directory.")] = Path("runs/latest"),
    workers: Annotated[int | None, typer.Option("--workers", help="Worker processes (default: cores).")] = None,
    backend: Annotated[Backend, typer.Option("--backend", help="Where runs execute.")] = Backend.local,
    ray_address: Annotated[str | None, typer.Option("--ray-address", help="Existing Ray cluster.")] = None,
    no_resume: Annotated[bool, typer.Option("--no-resume", help="Redo runs already in DIR.")] = False,
) -> int:
    """Run a benchmark suite: retarget, check, replay and score every clip x robot x method.
    Exit status 0 when every run ended ok, not_converged or infeasible; 1 when any failed."""
    from bench.commands.run import run as body

    return body(
        suite=suite,
        clips=clips or [],
        robots=robots,
        methods=methods,
        out=out,
        workers=workers,
        backend=backend.value,
        ray_address=ray_address,
        resume=not no_resume,
    )


@app.command()
def compare(
    dir: Path,
    by: Annotated[By, typer.Option("--by", help="Group rows by.")] = By.method,
    format: Annotated[TableFormat, typer.Option("--format", help="Table format.")] = TableFormat.md,
) -> None:
    """Compare the results in a run directory."""
    from bench.commands.run import compare as body

    body(dir, by.value, format.value)


@app.command()
def view(rrd_or_run_dir: Path) -> None:
    """Open a rerun recording (or a run directory's recordings) in the rerun viewer."""
    from bench.commands.replay import view as body

    body(rrd_or_run_dir)


def _fail(message: str, code: int) -> int:
    sys.stderr.write(f"mimicbench: error: {' '.join(str(message).split())}\n")
    return code


def main(argv: list[str] | None = None) -> int:
    debug = "--debug" in (argv if argv is not None else sys.argv[1:])
    try:
        result = app(args=argv, prog_name="mimicbench", standalone_mode=False)
        return result if isinstance(result, int) else 0
    except BadInput as exc:
        if debug:
            traceback.print_exc()
        return _fail(str(exc), 2)
    except typer.Exit as exc:
        return exc.exit_code
    except typer.Abort:
        return _fail("aborted", 130)
    except TyperException as exc:  # usage errors: unknown option, missing argument
        message = exc.format_message() if hasattr(exc, "format_message") else str(exc)
        return _fail(message, 2)
    except KeyboardInterrupt:
        return _fail("interrupted", 130)
    except Exception as exc:  # noqa: BLE001 - the CLI's last line of defence
        if debug:
            traceback.print_exc()
        return _fail(f"internal error: {type(exc).__name__}: {exc}", 1)


if __name__ == "__main__":
    sys.exit(main())
