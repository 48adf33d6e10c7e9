"""The `mpsbench` command line (`python -m comparisons.cli`).

Bad input exits with code 2 and one line naming what was wrong; a run that
blows up exits with code 3 after writing its last good state. The solvers come
from the registry, comparisons.solvers; their modules are imported only when
used (FiPy parses sys.argv on import, so it is never imported while our own
arguments are in sys.argv: see reference/fipy_solver/fipy_import.py). A run from
arrangement "relaxed" makes that arrangement first if it is not stored yet.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, NoReturn

from comparisons import solvers
from comparisons.studies import STUDY_NAMES

# Names only (mps.options imports no solver code), so --help can list what is allowed.
from mps.options import (
    BUOYANCY_FORMS,
    COMPRESSIBILITY_DEFAULT,
    DIFFUSION_METHODS,
    GRADIENTS,
    LAPLACIANS,
    MEAN_VELOCITIES,
    MIXED_WEIGHT_DEFAULT,
    POSITION_UPDATES,
    PPE_SOURCES,
    PRECONDITIONERS,
    RELAXATION_REFERENCE_COURANT,
    RELAXATION_SCALINGS,
    SAME_LAPLACIAN,
    SHIFTING_COEFFICIENT_DEFAULT,
    SHIFTINGS,
    SOLVES,
)
from mps.presets import PRESETS

EXIT_BAD_INPUT = 2
EXIT_BLOWUP = 3

SOLVERS = solvers.solver_names()
# The ways `arrangement relaxed` makes arrangement (a), the default first (the names of
# comparisons.relaxation.ROUTES, which loads MPS: kept here so --help loads no solver).
ARRANGEMENT_ROUTES = ("full", "split")

# Command-line flag -> MPS options key (the options-TOML keys; see mps/options.py).
MPS_FLAGS = {
    "method": "method",
    "particles": "particles",
    "spacing": "spacing",
    "arrangement": "arrangement",
    "jitter": "jitter_amplitude",
    "arrangement_seed": "arrangement_seed",
    "re_laplacian": "re_laplacian",
    "re_gradient": "re_gradient",
    "ppe_source": "ppe_source",
    "ppe_relaxation": "ppe_relaxation",
    "ppe_relaxation_scaling": "ppe_relaxation_scaling",
    "ppe_mixed_weight": "ppe_mixed_weight",
    "ppe_compressibility": "ppe_compressibility",
    "pressure_increment": "pressure_increment",
    "gradient": "gradient",
    "laplacian": "laplacian",
    "heat_laplacian": "heat_laplacian",
    "shifting": "shifting",
    "shifting_coefficient": "shifting_coefficient",
    "viscosity": "viscosity",
    "viscosity_preconditioner": "viscosity_preconditioner",
    "diffusion": "diffusion",
    "buoyancy": "buoyancy",
    "mean_velocity": "mean_velocity",
    "position_update": "position_update",
    "courant": "courant",
    "linear_solver": "linear_solver",
    "tolerance": "tolerance",
    "ppe_tolerance": "ppe_tolerance",
    "viscosity_tolerance": "viscosity_tolerance",
    "diffusion_tolerance": "diffusion_tolerance",
    "checkpoint_every": "checkpoint_every",
    "max_steps": "max_steps",
}


class InputError(ValueError):
    """Bad input found by the CLI itself."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:
        # One line, no usage dump: the message names what was wrong.
        self.exit(EXIT_BAD_INPUT, f"{self.prog}: error: {message} (see --help)\n")


# The exception types, besides the solvers' own (comparisons.solvers), that mean "the user
# gave bad input" to a command, by module and name. Each is a ValueError subclass raised
# before any work starts; imported lazily, like the solvers.
COMMAND_INPUT_ERRORS = {
    "reference.converged": ("ConvergedReferenceError",),
    "comparisons.bench_reference": ("BenchError",),
    "comparisons.store": ("RunSpecError",),
    "comparisons.executor": ("ExecutorError",),
    "comparisons.relaxation": ("SplitRouteError",),
    "comparisons.report_diff": ("ReportDiffError",),
    "comparisons.studies.common": ("StudyError",),
}


def _input_errors() -> tuple[type[BaseException], ...]:
    errors: list[type[BaseException]] = [InputError, *solvers.loaded_input_errors()]
    for module_name, names in COMMAND_INPUT_ERRORS.items():
        module = sys.modules.get(module_name)  # only modules in use can have raised
        if module is not None:
            errors.extend(getattr(module, name) for name in names if hasattr(module, name))
    return tuple(errors)


def _blowup_error() -> tuple[type[BaseException], ...]:
    """Every solver's stop (MPS's SimulationBlowup, the grids' NumericalBlowup)."""
    from mps.driver import RunStopped  # loads no solver

    return (RunStopped,)


# --------------------------------------------------------------------------- commands


def cmd_scenes(args: argparse.Namespace) -> int:
    from mps.scene import builtin_scene_names, load_scene

    for name in builtin_scene_names():
        print(f"{name:12s} {load_scene(name).description.splitlines()[0]}")
    return 0


def cmd_show(args: argparse.Namespace) -> int:
    from mps.scene import load_scene

    print(load_scene(args.scene, args.set).to_toml(), end="")
    return 0


def _solver_function(solver: str) -> Callable[..., Any]:
    try:
        return solvers.run_function(solver)
    except solvers.SolverUnavailableError as exc:
        raise InputError(f"--solver {solver}: {exc.reason}") from None


def _mps_options(args: argparse.Namespace) -> Any:
    """The options file's keys, then the flags over them: a preset (--method or the file's
    method key) is resolved last, under every key given beside it."""
    from mps.options import MPSOptions, read_options_toml

    data: dict[str, Any] = {}
    if args.options:
        path = Path(args.options)
        if not path.exists():
            raise InputError(f"--options {args.options}: no such file")
        data.update(read_options_toml(path))
    for flag, key in MPS_FLAGS.items():
        value = getattr(args, flag, None)
        if value is not None:
            data[key] = value
    if args.particles is not None and "spacing" in data and args.spacing is None:
        data.pop("spacing")
    if args.spacing is not None and "particles" in data and args.particles is None:
        data.pop("particles")
    return MPSOptions.from_dict(data)


def default_output(scene_name: str, solver: str, resolution: str) -> Path:
    return Path("runs") / f"{scene_name}-{solver}-{resolution}.nc"


def cmd_run(args: argparse.Namespace) -> int:
    from mps.io import write_run
    from mps.scene import load_scene

    scene = load_scene(args.scene, args.set)
    progress = not args.quiet
    started = time.perf_counter()
    if solvers.get_solver(args.solver).layout == solvers.PARTICLES:
        if args.grid is not None:
            raise InputError(f"--grid applies to grid solvers, not to --solver {args.solver}")
        options = _mps_options(args)
        run_mps = _solver_function(args.solver)
        from comparisons.relaxation import ensure_relaxed_arrangement

        ensure_relaxed_arrangement(scene, options, progress=progress)
        resolution = (
            f"N{options.particle_count}" if options.spacing is None else f"l0{options.spacing:g}"
        )
        out = Path(args.out) if args.out else default_output(scene.name, args.solver, resolution)
        run_mps(scene, options, out=out, progress=progress, resume=args.resume)
    else:
        mps_only = [f for f in MPS_FLAGS if getattr(args, f, None) is not None]
        if args.options or args.resume or mps_only:
            given = ", ".join("--" + f.replace("_", "-") for f in mps_only) or "--options/--resume"
            raise InputError(f"{given}: MPS options do not apply to --solver {args.solver}")
        from reference.grid import parse_grid

        grid = args.grid if args.grid is not None else "200"
        nx, ny = parse_grid(grid, scene)
        run = _solver_function(args.solver)
        out = Path(args.out) if args.out else default_output(scene.name, args.solver, f"{nx}x{ny}")
        ds = run(scene, (nx, ny), progress=progress)
        write_run(ds, out)
    if not args.quiet:
        print(f"wrote {out} ({time.perf_counter() - started:.1f} s)")
    return 0


def cmd_arrangement(args: argparse.Namespace) -> int:
    from comparisons.relaxation import (
        ROUTE_SPLIT,
        benard_box,
        make_relaxed_arrangement,
        make_split_arrangement,
    )

    box = benard_box(args.Lx, args.Ly)
    out = Path(args.out) if args.out else None
    progress = not args.quiet
    if args.route == ROUTE_SPLIT:
        coarse = Path(args.coarse) if args.coarse else None
        path = make_split_arrangement(
            box, args.particles, coarse=coarse, force=args.force, progress=progress, out=out
        )
    else:
        if args.coarse:
            raise InputError(f"--coarse {args.coarse}: applies to --route split only")
        path = make_relaxed_arrangement(
            box, args.particles, force=args.force, progress=progress, out=out
        )
    print(path)
    return 0


def _reference_levels(words: list[str] | None) -> tuple[int, ...] | None:
    """--levels as given: three grids, by spaces (64 128 256) or commas (200,400,800)."""
    if words is None:
        return None
    text = " ".join(words).replace(",", " ")
    try:
        levels = tuple(int(v) for v in text.split())
    except ValueError:
        raise InputError(f"--levels {' '.join(words)}: give three whole numbers") from None
    if len(levels) != 3 or sorted(levels) != list(levels):
        raise InputError(
            f"--levels {' '.join(words)}: give three increasing grids, e.g. 200,400,800"
        )
    return levels


def cmd_reference(args: argparse.Namespace) -> int:
    levels = _reference_levels(args.levels)
    if args.scene == "rayleigh_taylor":
        return _reference_rayleigh_taylor(args, levels)
    if args.end is not None or args.smoothing is not None:
        raise InputError("--end and --smoothing: only for the rayleigh_taylor reference")
    try:
        from reference.converged import make_converged_reference
    except ImportError:
        raise InputError("reference converged: not available in this build yet") from None
    path = make_converged_reference(
        Path(args.out or "runs/reference/converged_hot_blob.nc"),
        levels=levels or (200, 400, 800),
        progress=not args.quiet,
    )
    print(path)
    return 0


def _reference_rayleigh_taylor(args: argparse.Namespace, levels: tuple[int, ...] | None) -> int:
    from reference.converged_composition import (
        DEFAULT_LEVELS,
        DEFAULT_RAYLEIGH_TAYLOR_PATH,
        load_converged_rayleigh_taylor,
        make_converged_rayleigh_taylor,
        scalar_table,
    )

    path = make_converged_rayleigh_taylor(
        Path(args.out) if args.out else DEFAULT_RAYLEIGH_TAYLOR_PATH,
        levels=levels or DEFAULT_LEVELS,
        end_time=2000.0 if args.end is None else args.end,
        smoothing=0.0 if args.smoothing is None else args.smoothing,
        progress=not args.quiet,
    )
    print(scalar_table(load_converged_rayleigh_taylor(path)))
    print(path)
    return 0


def cmd_study(args: argparse.Namespace) -> int:
    try:
        module = importlib.import_module(f"comparisons.studies.{args.study}")
    except ImportError:
        raise InputError(f"study {args.study}: not available in this build yet") from None
    from comparisons.report import REPORT_DIR, write_study_page
    from comparisons.studies.common import StudySettings

    settings = StudySettings(
        quick=args.quick, scheduler=args.scheduler, progress=not args.quiet, out_dir=REPORT_DIR
    )
    result = module.run_study(settings)
    print(write_study_page(result, REPORT_DIR))
    return 0


def cmd_compare(args: argparse.Namespace) -> int:
    try:
        from comparisons.report import make_report
    except ImportError:
        raise InputError("compare: the report is not available in this build yet") from None
    path = make_report(
        quick=args.quick, full=args.full, scheduler=args.scheduler, from_store=args.from_store
    )
    print(path)
    return 0


def cmd_report_diff(args: argparse.Namespace) -> int:
    from comparisons.report_diff import report_differences

    differences = report_differences(Path(args.a), Path(args.b), rtol=args.rtol)
    for d in differences:
        print(d)
    print(
        f"{len(differences)} difference(s) between the tables of {args.a} and {args.b} "
        f"(wall and CPU time columns left out; rtol {args.rtol:g})"
    )
    return 1 if differences else 0


def cmd_bench(args: argparse.Namespace) -> int:
    out_dir = Path(args.out)
    written = []
    for module_name, function in (
        ("comparisons.bench_mps", "run_bench"),
        ("comparisons.bench_reference", "run_reference_bench"),
    ):
        try:
            module = importlib.import_module(module_name)
        except ImportError as exc:
            print(f"skipping {module_name}: not available ({exc})")
            continue
        written.append(getattr(module, function)(out_dir, quick=args.quick))
    for path in written:
        print(path)
    return 0


# --------------------------------------------------------------------------- parser


def _add_scene_overrides(parser: argparse.ArgumentParser) -> None:
    """--set KEY=VALUE, repeatable: changes to the scene a command works on."""
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a scene key, e.g. physics.Ra=1e4 (repeatable)",
    )


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="mpsbench",
        description="MPS particle method vs Eulerian references for 2-D Boussinesq convection.",
    )
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    p = sub.add_parser("scenes", help="list the built-in scenes")
    p.set_defaults(func=cmd_scenes)

    p = sub.add_parser("show", help="print a scene's resolved TOML")
    p.add_argument("scene", help="built-in scene name or path to a scene TOML")
    _add_scene_overrides(p)
    p.set_defaults(func=cmd_show)

    p = sub.add_parser("run", help="run one scene with one solver")
    p.add_argument("scene", help="built-in scene name or path to a scene TOML")
    p.add_argument("--solver", choices=SOLVERS, default="mps")
    _add_scene_overrides(p)
    p.add_argument("--out", help="run file to write (default runs/SCENE-SOLVER-RES.nc)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--grid", help="grid solvers: N cells per unit length, or NXxNY")
    m = p.add_argument_group("MPS method options (also from --options FILE.toml)")
    m.add_argument("--options", help="MPS options TOML; flags override it")
    m.add_argument(
        "--method",
        choices=tuple(PRESETS),
        help="a named method (mps.presets): seed (the seed study's), best (the measured "
        "best variant) or stokes (the best for the Stokes limit: the provisional step feels "
        "the last pressure); the other flags override its values",
    )
    m.add_argument("--particles", type=int, help="fluid particle count N (l0 = sqrt(area/N))")
    m.add_argument("--spacing", type=float, help="particle spacing l0 (instead of --particles)")
    m.add_argument("--arrangement", help="lattice | hex | jitter | relaxed | PATH to a run file")
    m.add_argument("--jitter", type=float, help="jitter amplitude as a fraction of l0")
    m.add_argument("--arrangement-seed", type=int)
    m.add_argument("--re-laplacian", type=float, help="Laplacian radius in units of l0 [4.0]")
    m.add_argument("--re-gradient", type=float, help="gradient/density radius in l0 [2.1]")
    m.add_argument("--ppe-source", help=f"pressure Poisson source: {' | '.join(PPE_SOURCES)}")
    m.add_argument(
        "--ppe-relaxation", type=float, help="relaxation of the density source (0, 1] [0.2]"
    )
    m.add_argument(
        "--ppe-relaxation-scaling",
        choices=list(RELAXATION_SCALINGS),
        help="the density source's relaxation gamma per step, or times (dt / dt_ref)^k, k = 1 "
        f"(per-time) or 2 (fixed-stiffness), dt_ref the step at Courant "
        f"{RELAXATION_REFERENCE_COURANT} [per-step]",
    )
    m.add_argument(
        "--ppe-mixed-weight",
        type=float,
        help=f"gamma of the mixed source, [0, 1] [{MIXED_WEIGHT_DEFAULT}]",
    )
    m.add_argument(
        "--ppe-compressibility",
        type=float,
        help=f"alpha of the mixed source (diagonal alpha/l0^2), >= 0 [{COMPRESSIBILITY_DEFAULT}]",
    )
    m.add_argument(
        "--pressure-increment",
        type=float,
        help="beta of the splitting: the provisional step feels -beta grad p^n and the "
        "pressure equation gives the increment, [0, 1] (0: non-incremental, the seed's) [0]",
    )
    m.add_argument("--gradient", help=f"pressure gradient: {' | '.join(GRADIENTS)}")
    m.add_argument("--laplacian", help=f"viscosity Laplacian: {' | '.join(LAPLACIANS)}")
    m.add_argument(
        "--heat-laplacian",
        help=f"heat-diffusion Laplacian: {SAME_LAPLACIAN} (that of --laplacian) | "
        f"{' | '.join(LAPLACIANS)}",
    )
    m.add_argument("--shifting", help=f"particle shifting: {' | '.join(SHIFTINGS)}")
    m.add_argument(
        "--shifting-coefficient",
        type=float,
        help=f"A in D = A l0 |u| dt, > 0 [{SHIFTING_COEFFICIENT_DEFAULT}]",
    )
    m.add_argument("--viscosity", choices=DIFFUSION_METHODS, help="[implicit]")
    m.add_argument(
        "--viscosity-preconditioner",
        choices=PRECONDITIONERS,
        help="the implicit viscous solve's preconditioner: jacobi, or amg (a reused V-cycle "
        "whose iterations do not grow with resolution; the Stokes limit) [jacobi]",
    )
    m.add_argument("--diffusion", choices=DIFFUSION_METHODS, help="[implicit]")
    m.add_argument("--buoyancy", choices=BUOYANCY_FORMS, help="buoyancy form [full]")
    m.add_argument(
        "--mean-velocity",
        choices=MEAN_VELOCITIES,
        help="free, or zero: each step removes the fluid's mean velocity and mean advection "
        "(a closed box's exact flow has none) [free]",
    )
    m.add_argument(
        "--position-update",
        choices=POSITION_UPDATES,
        help="how a step moves the particles: end-of-step (r += dt u^{n+1}, the seed's) or "
        "trapezoidal (r += dt (u^n + u^{n+1}) / 2, second order) [end-of-step]",
    )
    m.add_argument("--courant", type=float, help="Courant number in (0, 1] [0.2]")
    m.add_argument("--linear-solver", help="cg-amg | cg-ilu | direct")
    m.add_argument("--tolerance", type=float, help="relative residual of the linear solves")
    for solve in SOLVES:
        m.add_argument(
            f"--{solve}-tolerance",
            type=float,
            help=f"relative residual of the {solve} solve [--tolerance]",
        )
    m.add_argument("--checkpoint-every", type=int, help="write a checkpoint every K steps")
    m.add_argument("--max-steps", type=int, help="stop after this many steps (smoke tests)")
    m.add_argument("--resume", action="store_true", help="continue from the run's checkpoint")
    p.set_defaults(func=cmd_run)

    p = sub.add_parser("arrangement", help="make a particle arrangement")
    p.add_argument("kind", choices=("relaxed",))
    p.add_argument("--particles", type=int, default=2500)
    p.add_argument("--Lx", type=float, default=1.0)
    p.add_argument("--Ly", type=float, default=1.0)
    p.add_argument("--force", action="store_true", help="remake even if cached")
    p.add_argument("--out", help="file to write (default: the cache, runs/arrangements/)")
    p.add_argument(
        "--route",
        choices=ARRANGEMENT_ROUTES,
        default=ARRANGEMENT_ROUTES[0],
        help="full: benard from a square lattice to steady state; split: the stored "
        "arrangement of N/4 split in four and relaxed briefly",
    )
    p.add_argument(
        "--coarse",
        help="split: the arrangement of N/4 to split (default: the stored one, found as runs "
        "find it)",
    )
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=cmd_arrangement)

    p = sub.add_parser(
        "reference", help="make a grid-converged reference (hot_blob or rayleigh_taylor)"
    )
    p.add_argument("kind", choices=("converged",))
    p.add_argument("scene", nargs="?", default="hot_blob", choices=("hot_blob", "rayleigh_taylor"))
    p.add_argument(
        "--levels",
        nargs="+",
        help="three grids, each twice the last (hot_blob: 200,400,800; rayleigh_taylor: "
        "64 128 256)",
    )
    p.add_argument("--end", type=float, help="rayleigh_taylor: end time (default 2000)")
    p.add_argument(
        "--smoothing",
        type=float,
        help="rayleigh_taylor: half-width of the initial interface's smoothing (default 0)",
    )
    p.add_argument(
        "--out",
        help="file to write (default runs/reference/converged_hot_blob.nc or "
        "runs/reference/converged_rayleigh_taylor.nc)",
    )
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=cmd_reference)

    p = sub.add_parser("study", help="run a study")
    p.add_argument(
        "study",
        choices=STUDY_NAMES,
    )
    p.add_argument("--quick", action="store_true")
    p.add_argument("--scheduler", help="dask.distributed scheduler address (default: local pool)")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=cmd_study)

    p = sub.add_parser("compare", help="regenerate reports/ (the main job)")
    p.add_argument("--quick", action="store_true", help="reduced version, a few minutes")
    p.add_argument("--full", action="store_true", help="the full study sets")
    p.add_argument("--scheduler", help="dask.distributed scheduler address")
    p.add_argument(
        "--from-store",
        action="store_true",
        help="make no run: render from the runs the store holds (a missing one reads "
        "'not made', and the index counts them)",
    )
    p.set_defaults(func=cmd_compare)

    p = sub.add_parser(
        "report-diff",
        help="compare two report folders table by table (exit 1 if they differ); for "
        "example a fresh clone's `make compare` against the committed reports/",
    )
    p.add_argument("a", help="a report folder (e.g. reports)")
    p.add_argument("b", help="the other report folder")
    p.add_argument(
        "--rtol", type=float, default=0.0, help="relative tolerance of numbers [0: the same]"
    )
    p.set_defaults(func=cmd_report_diff)

    p = sub.add_parser("bench", help="benchmarks into reports/bench/")
    p.add_argument("--quick", action="store_true")
    p.add_argument("--out", default="reports/bench")
    p.set_defaults(func=cmd_bench)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except _input_errors() as exc:
        print(f"mpsbench: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except _blowup_error() as exc:
        print(f"mpsbench: run stopped: {exc}", file=sys.stderr)
        return EXIT_BLOWUP
    except KeyboardInterrupt:
        print("mpsbench: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
