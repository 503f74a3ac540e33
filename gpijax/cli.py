"""The ``gpijax`` command line: a thin layer over the public functions.

Bad input of any kind prints one line ``gpijax: error: ...`` and exits with status 2: arguments
are checked by type and range when parsed, output paths (extension, folder writable, not a
directory) before any work, sizes before any allocation. Anything else is a bug: it keeps its
traceback, after a one-line hint.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import os
import sys

from . import __version__
from .errors import GpijaxError
from .fileio import (
    ANIMATION_EXTENSIONS,
    HDF5_EXTENSIONS,
    PLOT_EXTENSIONS,
    atomic_write_text,
    check_output_path,
    json_safe,
)
from .progress import print_progress
from .registry import controller_names, controllers, get_controller
from .safety import CONTACT_PROBABILITY, check_probability

MAX_SEEDS = 10_000


def number_arg(lo: float | None = None, hi: float | None = None, lo_open: bool = False):
    """An argparse type: a finite float in ``[lo, hi]`` (``(lo, hi]`` with ``lo_open``)."""

    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
        if not math.isfinite(v):
            raise argparse.ArgumentTypeError(f"must be a finite number, got {text!r}")
        if lo is not None and (v <= lo if lo_open else v < lo):
            word = "greater than" if lo_open else "at least"
            raise argparse.ArgumentTypeError(f"must be {word} {lo:g}, got {text!r}")
        if hi is not None and v > hi:
            raise argparse.ArgumentTypeError(f"must be at most {hi:g}, got {text!r}")
        return v

    parse.__name__ = "number"
    return parse


def probability_arg(text: str) -> float:
    """An argparse type: a contact probability in (0, 0.5)."""
    try:
        return check_probability(text, "value")
    except GpijaxError as exc:
        raise argparse.ArgumentTypeError(str(exc).replace("value must be", "must be")) from None


def integer_arg(lo: int, hi: int):
    """An argparse type: a decimal integer in ``[lo, hi]``."""

    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
        if v < lo:
            raise argparse.ArgumentTypeError(f"must be at least {lo}, got {text!r}")
        if v > hi:
            raise argparse.ArgumentTypeError(f"must be at most {hi:,}, got {text!r}")
        return v

    parse.__name__ = "integer"
    return parse


class _Parser(argparse.ArgumentParser):
    def __init__(self, *a, **kw):
        kw.setdefault("formatter_class", _HelpFormatter)
        super().__init__(*a, **kw)

    def error(self, message: str):  # one line, exit 2, no usage dump
        self.exit(2, f"gpijax: error: {' '.join(message.split())}\n")

    def missing_command(self) -> None:
        """No subcommand given: one line naming the choices, with the usage, exit 2."""
        usage = " ".join(self.format_usage().split())
        self.error(f"a command is required; {usage} (`{self.prog} --help` for more)")


class _HelpFormatter(argparse.RawDescriptionHelpFormatter):
    """``--help`` shows each option's default (unless the help text already says it)."""

    def _get_help_string(self, action):
        text = action.help or ""
        d = action.default
        if (
            "default" in text
            or not action.option_strings
            or d is None
            or d is argparse.SUPPRESS
            or isinstance(d, bool)
            or d == []
        ):
            return text
        return f"{text} (default: %(default)s)"


class _StderrHandler(logging.Handler):
    """Library warnings as ``gpijax: warning: ...`` on the current ``sys.stderr``."""

    def emit(self, record: logging.LogRecord) -> None:
        try:
            level = record.levelname.lower()
            print(f"gpijax: {level}: {' '.join(record.getMessage().split())}", file=sys.stderr)
        except Exception:  # pragma: no cover - never let a log line break a command
            self.handleError(record)


def _add_scenario_args(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--scenario",
        metavar="NAME|FILE",
        help="a suite scenario by name (`gpijax scenario list`) or a TOML file (default: `default`)",
    )
    from .scenario import COST_PRESETS

    p.add_argument(
        "--preset", choices=tuple(COST_PRESETS), help="cost preset (default: the scenario's)"
    )
    p.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="SECTION.KEY=VALUE",
        help="override one scenario field, e.g. --set cost.q=50 (repeatable)",
    )


def _add_gpi_args(p: argparse.ArgumentParser) -> None:
    from .settings import MAX_EVAL_SWEEPS, MAX_ITER, TRANSITIONS, SolverSettings

    d = SolverSettings()
    p.add_argument("--res", default=d.res_str, help="error grid NXxNYxNTH")
    p.add_argument("--controls", default=d.controls_str, help="control grid NVxNW")
    p.add_argument(
        "--extent",
        type=number_arg(0.0, lo_open=True),
        default=d.extent,
        help="grid half-width E in metres",
    )
    p.add_argument(
        "--transition",
        choices=TRANSITIONS,
        default=d.transition,
        help="transition model",
    )
    p.add_argument(
        "--quadrature",
        type=integer_arg(1, 5),
        default=d.quadrature,
        help="Gauss-Hermite points per axis of the interp model",
    )
    p.add_argument(
        "--eval-sweeps",
        type=integer_arg(0, MAX_EVAL_SWEEPS),
        default=d.eval_sweeps,
        help="policy-evaluation sweeps per improvement",
    )
    p.add_argument(
        "--tol",
        type=number_arg(0.0, lo_open=True),
        default=d.tol,
        help="relative sup-norm Bellman residual tolerance",
    )
    p.add_argument(
        "--max-iter", type=integer_arg(1, MAX_ITER), default=d.max_iter, help="maximum improvements"
    )
    p.add_argument(
        "--obstacle-cost",
        type=number_arg(0.0),
        default=d.obstacle_cost,
        help="stage cost of a node outside the free space",
    )
    p.add_argument(
        "--obstacle-margin",
        type=number_arg(0.0),
        default=d.obstacle_margin,
        help="grow the obstacles by this margin (m) in the stage cost",
    )
    p.add_argument(
        "--devices",
        type=integer_arg(1, 65536),
        default=None,
        metavar="N",
        help="split the time axis over at most N local devices (default: all; on CPU one per core)",
    )
    p.add_argument(
        "--max-memory",
        type=number_arg(0.0, lo_open=True),
        default=None,
        metavar="GIB",
        help="refuse to solve when the estimated peak exceeds this (default: available memory)",
    )


def _add_process_args(p: argparse.ArgumentParser) -> None:
    """Multi-host flags of ``gpijax solve`` (``jax.distributed``)."""
    p.add_argument(
        "--coordinator",
        default=None,
        metavar="HOST:PORT",
        help="multi-host solve: the coordinator (process 0) address (or $JAX_COORDINATOR_ADDRESS)",
    )
    p.add_argument(
        "--num-processes",
        type=integer_arg(1, 65536),
        default=None,
        metavar="N",
        help="multi-host solve: number of processes (or $JAX_NUM_PROCESSES)",
    )
    p.add_argument(
        "--process-id",
        type=integer_arg(0, 65535),
        default=None,
        metavar="I",
        help="multi-host solve: this process (or $JAX_PROCESS_ID); only 0 writes files",
    )


def _settings_from_args(args):
    from .settings import SolverSettings

    return SolverSettings.from_options(args)


def _controller_name(text: str) -> str:
    """An argparse type: a registered controller (one named by a plugin that failed to load is
    refused with the reason)."""
    if text in controller_names():
        return text
    try:
        get_controller(text)
    except GpijaxError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return text


SCENARIO_HELP = """\
The scenario: robot, world (workspace; obstacle discs, boxes, polygons), reference, cost and
episode. Every number of the reference problem is a default, so `gpijax scenario show` with no options prints
the reference scenario as a TOML file to start from; `--scenario NAME` picks one of the suite
(`gpijax scenario list`), `--set` overrides single fields.

The problem, its numbers, the scenario suite and how a run is scored (tracking_error, the sum
over the episode of sqrt(|p - r|^2 + wrap(theta - alpha)^2), collision and outside steps,
clearance, step time; the mean and 95 % Student-t interval over seeds) are described in
docs/scenario.md in the source tree."""


def build_parser() -> argparse.ArgumentParser:
    from .settings import DEFAULT_LOOKUP_MODE as DEFAULT_MODE
    from .settings import LOOKUP_MODES as MODES

    p = _Parser(prog="gpijax", description=__doc__.splitlines()[0])
    p.set_defaults(_parser=p)
    p.add_argument("--version", action="version", version=f"gpijax {__version__}")
    sub = p.add_subparsers(dest="command", parser_class=_Parser)

    sim = sub.add_parser(
        "simulate",
        help="run a controller in closed loop and score it",
        description="Run a controller in closed loop on the scenario and score it\n"
        "(the scores: docs/scenario.md, 'How a run is scored').",
    )
    sim.add_argument(
        "--controller",
        type=_controller_name,
        choices=controller_names(),
        default="simple",
        help="the controller",
    )
    _add_scenario_args(sim)
    sim.add_argument("--seeds", type=integer_arg(1, MAX_SEEDS), default=1, help="run seeds 0..N-1")
    sim.add_argument("--json", metavar="OUT", help="write per-seed scores and summary as JSON")
    sim.add_argument("--plot", metavar="OUT.png", help="plot the episode of seed 0")
    sim.add_argument("--animate", metavar="OUT.gif", help="animate the episode of seed 0")
    sim.add_argument(
        "--policy", metavar="F.h5", help="GPI: policy file to serve (else cache, else solve)"
    )
    sim.add_argument(
        "--lookup",
        choices=MODES,
        default=DEFAULT_MODE,
        help="GPI: how the lookup controller reads the policy (lookahead tracked best, see README)",
    )
    sim.add_argument(
        "--no-extend",
        dest="extend",
        action="store_false",
        help="GPI lookahead: clamp errors beyond the grid instead of extending the value there",
    )
    sim.add_argument(
        "--no-guard",
        dest="guard",
        action="store_false",
        help="GPI lookahead: do not check the true next position against obstacles and walls",
    )
    _add_gpi_args(sim)
    sim.add_argument("--quiet", action="store_true", help="GPI: no solve progress on a cache miss")
    for entry in controllers():  # each registered controller's own flags (the CEC's: cec.registry)
        if entry.add_arguments is not None:
            entry.add_arguments(sim)
    sim.add_argument(
        "--contact-probability",
        type=probability_arg,
        default=CONTACT_PROBABILITY,
        help="both controllers: the per-step contact probability behind the safety margins "
        f"(default {CONTACT_PROBABILITY:g})",
    )
    sim.add_argument(
        "--no-safety",
        dest="safety",
        action="store_false",
        help="both controllers: do not apply the last-resort check of the next position",
    )

    scn = sub.add_parser("scenario", help="show the resolved scenario", description=SCENARIO_HELP)
    scn.set_defaults(_parser=scn)
    scn_sub = scn.add_subparsers(dest="scenario_command", parser_class=_Parser)
    show = scn_sub.add_parser(
        "show", help="print the resolved scenario as TOML", description=SCENARIO_HELP
    )
    _add_scenario_args(show)
    scn_sub.add_parser(
        "list",
        help="list the scenario suite shipped with the package",
        description="List the scenario suite (described in docs/scenario.md, 'The scenario suite').",
    )

    solve = sub.add_parser("solve", help="solve the GPI policy (or load it from the cache)")
    _add_scenario_args(solve)
    _add_gpi_args(solve)
    _add_process_args(solve)
    solve.add_argument("--force", action="store_true", help="recompute even on a cache hit")
    solve.add_argument("--out", metavar="F.h5", help="also write the policy file here")
    solve.add_argument("--quiet", action="store_true", help="no progress output")

    cache = sub.add_parser(
        "cache",
        help="list or clear the policy cache",
        description="The policy cache: $GPIJAX_CACHE, else $XDG_CACHE_HOME/gpijax, else "
        "~/.cache/gpijax.",
    )
    cache.set_defaults(_parser=cache)
    cache_sub = cache.add_subparsers(dest="cache_command", parser_class=_Parser)
    cache_sub.add_parser("list", help="list the cached policies (path, size, grid, age)")
    cache_sub.add_parser("clear", help="remove every cached policy")

    info = sub.add_parser("info", help="print what a policy file holds")
    info.add_argument("file", metavar="F.h5")

    exp = sub.add_parser(
        "export-mdp", help="write the whole discretized MDP of a small grid to HDF5"
    )
    _add_scenario_args(exp)
    _add_gpi_args(exp)
    exp.add_argument("--out", required=True, metavar="F.h5")
    return p


def _scenario(args):
    from .scenario import load_scenario
    from .validation import scenario_warnings

    scenario = load_scenario(args.scenario, overrides=args.overrides, preset=args.preset)
    for line in scenario_warnings(scenario):
        logging.getLogger("gpijax").warning(line)
    return scenario


def _print_table(name: str, result: dict) -> None:
    from .scores import SCORE_NAMES, format_ci

    n = len(result["runs"])
    print(f"controller {name}, {n} seed{'s' if n != 1 else ''}")
    print(f"  {'score':<16}{'mean':>12}{'± ci95':>10}")
    # the scores, then controller statistics (clamped steps, solver failures, ...)
    keys = [k for k in SCORE_NAMES if k in result["summary"]]
    keys += [k for k in result["summary"] if k not in SCORE_NAMES]
    for key in keys:
        s = result["summary"][key]
        print(f"  {key:<16}{s['mean']:>12.3f}{format_ci(s['ci95']):>10}")


def make_controller(args, scenario):
    """Build the controller named by ``args.controller`` through the registry
    (:mod:`gpijax.registry`; GPI solves or loads its policy first)."""
    return get_controller(args.controller).factory(scenario, args)


def simulate_options(**overrides) -> argparse.Namespace:
    """The options of ``gpijax simulate`` with every flag at its default, then ``overrides``
    (by destination name, e.g. ``controller="cec", horizon=10``): what a registered
    controller's factory reads (:mod:`gpijax.registry`).

    >>> simulate_options(controller="gpi").lookup
    'lookahead'
    """
    if "controller" in overrides:
        get_controller(overrides["controller"])  # a one-line error for an unknown or broken one
    args = build_parser().parse_args(["simulate"])
    unknown = sorted(set(overrides) - set(vars(args)))
    if unknown:
        raise GpijaxError(f"unknown option(s) of gpijax simulate: {', '.join(unknown)}")
    for key, value in overrides.items():
        setattr(args, key, value)
    return args


def _check_outputs(*items) -> None:
    """``(path, flag, extensions)`` triples: every output is checked before any work starts."""
    seen = {}
    for path, flag, exts in items:
        if path is None:
            continue
        check_output_path(path, flag, exts)
        key = os.path.abspath(path)
        if key in seen:
            raise GpijaxError(f"{flag} {path!r}: the same file as {seen[key]}")
        seen[key] = flag


def cmd_simulate(args) -> int:
    from .scenario_toml import dumps_toml
    from .simulation import run_seeds, simulate

    if args.seeds < 1:
        raise GpijaxError(f"--seeds must be at least 1, got {args.seeds}")
    _check_outputs(
        (args.json, "--json", None),
        (args.plot, "--plot", PLOT_EXTENSIONS),
        (args.animate, "--animate", ANIMATION_EXTENSIONS),
    )
    scenario = _scenario(args)
    _settings_from_args(args)  # a bad --res or --controls is refused whatever the controller
    ctrl = make_controller(args, scenario)
    result = run_seeds(scenario, ctrl, range(args.seeds))
    _print_table(args.controller, result)
    if args.json:
        doc = {"controller": args.controller, "scenario": dumps_toml(scenario), **result}
        atomic_write_text(args.json, json.dumps(json_safe(doc), indent=2, allow_nan=False))
    if args.plot or args.animate:
        _use_agg()
        ep = simulate(scenario, ctrl, seed=0)
        if args.plot:
            from .plots import plot_episodes

            plot_episodes({args.controller: ep}, scenario, args.plot, close=True)
        if args.animate:
            from .plots import animate_episode

            animate_episode(ep, scenario, args.animate, name=args.controller)
    return 0


def cmd_scenario(args) -> int:
    from .scenario_toml import dumps_toml

    if args.scenario_command == "list":
        from .scenarios import SUITE, describe

        width = max(map(len, SUITE))
        for name in SUITE:
            print(f"{name:<{width}}  {describe(name)}")
        return 0
    sys.stdout.write(dumps_toml(_scenario(args)))
    return 0


def cmd_solve(args) -> int:
    _check_outputs((args.out, "--out", HDF5_EXTENSIONS))
    scenario = _scenario(args)
    settings = _settings_from_args(args)
    from .cache import solve_cached
    from .devices import is_main_process, start_processes

    start_processes(args.coordinator, args.num_processes, args.process_id)

    _, path = solve_cached(
        scenario,
        settings,
        force=args.force,
        out=args.out,
        max_memory_gib=args.max_memory,
        progress=None if args.quiet else print_progress,
        devices=args.devices,
    )
    if not is_main_process():
        print("policy: (written by process 0)")
        return 0
    print(f"policy: {path if path is not None else '(not cached, see the warning)'}")
    if args.out:
        print(f"written: {args.out}")
    return 0


def cmd_cache(args) -> int:
    import time

    from .cache import cache_dir, cache_entries, clear_cache

    if args.cache_command == "clear":
        gone = clear_cache()
        print(f"removed {len(gone)} file{'s' if len(gone) != 1 else ''} from {cache_dir()}")
        return 0
    entries = cache_entries()
    print(f"{cache_dir()}: {len(entries)} cached polic{'ies' if len(entries) != 1 else 'y'}")
    import h5py

    now = time.time()
    for p in entries:
        try:
            with h5py.File(p, "r") as f:
                settings = json.loads(f.attrs.get("settings_json", "{}"))
            grid = "x".join(map(str, settings.get("res", []))) or "?"
            controls = "x".join(map(str, settings.get("controls", []))) or "?"
        except (OSError, ValueError, TypeError):
            grid, controls = "unreadable", "?"
        age_h = (now - p.stat().st_mtime) / 3600
        size = p.stat().st_size / 1024**2
        print(
            f"  {p.name}  {size:7.1f} MiB  grid {grid:<10} controls {controls:<6} {age_h:7.1f} h old"
        )
    return 0


def cmd_info(args) -> int:
    from .describe import describe_policy_file

    print(describe_policy_file(args.file))
    return 0


def cmd_export(args) -> int:
    _check_outputs((args.out, "--out", HDF5_EXTENSIONS))
    scenario, settings = _scenario(args), _settings_from_args(args)
    from .mdp_export import export_mdp

    export_mdp(scenario, settings, args.out, max_memory_gib=args.max_memory)
    print(f"written: {args.out}")
    return 0


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if (
        args.command is None
        or (args.command == "scenario" and args.scenario_command is None)
        or (args.command == "cache" and args.cache_command is None)
    ):
        args._parser.missing_command()
    log = logging.getLogger("gpijax")
    handler = _StderrHandler(logging.WARNING)
    log.addHandler(handler)
    try:
        return _run(args)
    finally:
        log.removeHandler(handler)


def _use_agg() -> None:
    """Files only: the CLI draws with the non-interactive Agg backend (before pyplot is loaded)."""
    if "matplotlib.pyplot" not in sys.modules:
        import matplotlib

        matplotlib.use("Agg")


def error_line(exc: Exception) -> str:
    """The one-line message of a library error, a settings field named by its flag.

    >>> from gpijax.settings import SolverSettings
    >>> try:
    ...     SolverSettings(eval_sweeps=-1)
    ... except Exception as exc:
    ...     print(exc, "|", error_line(exc))
    eval_sweeps must be non-negative, got -1 | --eval-sweeps must be non-negative, got -1
    """
    line = " ".join(str(exc).split())  # one line, whatever the message held
    field = getattr(exc, "field", None)
    if field and line.startswith(field):
        line = "--" + field.replace("_", "-") + line[len(field) :]
    return line


def _run(args) -> int:
    handlers = {
        "simulate": cmd_simulate,
        "scenario": cmd_scenario,
        "solve": cmd_solve,
        "cache": cmd_cache,
        "info": cmd_info,
        "export-mdp": cmd_export,
    }
    try:
        return handlers[args.command](args)
    except GpijaxError as exc:
        print(f"gpijax: error: {error_line(exc)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("gpijax: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # e.g. `gpijax info f.h5 | head -1`
        with open(os.devnull, "w") as devnull:
            os.dup2(devnull.fileno(), sys.stdout.fileno())
        return 141
    except Exception:
        # not a foreseen failure: a bug. Keep its traceback, after a hint.
        print(
            "gpijax: internal error (a bug, not bad input): please report it with the traceback below",
            file=sys.stderr,
        )
        raise


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
