"""The ``gpijax`` command line: a thin layer over the public functions.

Bad input of any kind prints one line ``gpijax: error: ...`` and exits with status 2: arguments
are checked by type (and the others' by range) when parsed, the settings' values by their
dataclass (one table per field, :mod:`gpijax.flags`) before any work, output paths (extension,
folder writable, not a directory) before any work, sizes before any allocation. A settings field
is named by its flag (``--eval-sweeps``), or by the ``--set`` item that set it. Anything else is
a bug: it keeps its traceback, after a one-line hint.

The settings flags are generated from the dataclasses' fields (:class:`~gpijax.SolverSettings`,
the ``gpi`` section; a registered controller's settings, ``cec``: :class:`cec.CECSettings`), and
``--set SECTION.FIELD=VALUE`` reaches every field of them (:func:`command_settings`).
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
from .flags import (
    add_settings_flags,
    culprit,
    field_specs,
    format_value,
    parse_text,
    settings_from_options,
)
from .progress import print_progress
from .registry import controller_names, controllers, get_controller, unavailable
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


def list_arg(one, what: str):
    """An argparse type: one or more comma-separated values, each parsed by ``one``."""

    def parse(text: str) -> tuple:
        parts = text.split(",")
        if not text.strip() or any(not p.strip() for p in parts):
            raise argparse.ArgumentTypeError(f"not a comma-separated list of {what}: {text!r}")
        return tuple(one(p.strip()) for p in parts)

    parse.__name__ = f"{what} list"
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


SET_SCENARIO_HELP = (
    "override one field (repeatable): of the scenario as SECTION.KEY=VALUE, VALUE in TOML "
    "(e.g. cost.q=50)"
)
SET_SETTINGS_HELP = (
    "; of the settings as {sections}.FIELD=VALUE, FIELD the name in Python of a field listed "
    "below and VALUE written as on its flag, e.g. {examples} (a switch takes true or false, a "
    "flag shown as X|none also none). A --set item wins over the flag"
)
#: ``--set`` examples of the settings sections.
SET_EXAMPLES = {
    "gpi": ("gpi.eval_sweeps=3 (--eval-sweeps 3)", "gpi.res=7x7x8"),
    "cec": ("cec.max_iter=50 (--cec-max-iter 50)", "cec.detour=false (--no-detour)"),
}


def _add_scenario_args(p: argparse.ArgumentParser, sections: dict | None = None) -> None:
    """``--scenario``, ``--preset`` and ``--set`` (of the scenario, and of the settings
    ``sections``, ``name -> settings dataclass``: :func:`command_settings`)."""
    p.add_argument(
        "--scenario",
        metavar="NAME|FILE",
        help="a suite scenario by name (`gpijax scenario list`) or a TOML file (default: `default`)",
    )
    from .scenario import COST_PRESETS

    p.add_argument(
        "--preset", choices=tuple(COST_PRESETS), help="cost preset (default: the scenario's)"
    )
    text = SET_SCENARIO_HELP
    if sections:
        examples = [e for name in sections for e in SET_EXAMPLES.get(name, (f"{name}.FIELD=5",))]
        text += SET_SETTINGS_HELP.format(sections="|".join(sections), examples=", ".join(examples))
    p.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="SECTION.KEY=VALUE",
        help=text,
    )
    p.set_defaults(_sections=dict(sections or {}))


def _settings_title(section: str, cls) -> str:
    """The help group of a settings dataclass's flags."""
    return f"{section} settings ({cls.__module__}.{cls.__name__}; each also --set {section}.FIELD=VALUE)"


def _add_count(p, flag: str, help: str, lo: int = 1, hi: int = 65536, metavar: str = "N") -> None:
    """An optional integer flag (a count of devices or processes, or a process id)."""
    p.add_argument(flag, type=integer_arg(lo, hi), default=None, metavar=metavar, help=help)


def _add_resource_args(p: argparse.ArgumentParser) -> None:
    """The devices and memory a GPI solve may use (not settings: they do not change the policy)."""
    _add_count(
        p,
        "--devices",
        "split the time axis over at most N local devices (default: all; on CPU one per core)",
    )
    p.add_argument(
        "--max-memory",
        type=number_arg(0.0, lo_open=True),
        default=None,
        metavar="GIB",
        help="refuse to solve when the estimated peak exceeds this (default: available memory)",
    )


def _add_gpi_args(p: argparse.ArgumentParser) -> None:
    """One flag per :class:`~gpijax.settings.SolverSettings` field, and the solve's resources."""
    from .settings import SolverSettings

    add_settings_flags(p, SolverSettings, _settings_title("gpi", SolverSettings))
    _add_resource_args(p)


def _add_process_args(p: argparse.ArgumentParser) -> None:
    """Multi-host flags of ``gpijax solve`` (``jax.distributed``)."""
    p.add_argument(
        "--coordinator",
        default=None,
        metavar="HOST:PORT",
        help="multi-host solve: the coordinator (process 0) address (or $JAX_COORDINATOR_ADDRESS)",
    )
    _add_count(
        p, "--num-processes", "multi-host solve: number of processes (or $JAX_NUM_PROCESSES)"
    )
    _add_count(
        p,
        "--process-id",
        "multi-host solve: this process (or $JAX_PROCESS_ID); only 0 writes files",
        lo=0,
        hi=65535,
        metavar="I",
    )


def _controller_settings() -> dict[str, type]:
    """``name -> settings dataclass`` of the registered controllers that have one."""
    return {e.name: e.settings for e in controllers() if e.settings is not None}


def _add_controller_args(p: argparse.ArgumentParser) -> None:
    """Every registered controller's flags: its settings' (one per field) and its own others."""
    for entry in controllers():
        if entry.settings is not None:
            add_settings_flags(p, entry.settings, _settings_title(entry.name, entry.settings))
        if entry.add_arguments is not None:
            entry.add_arguments(p)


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


def _add_simulate(sub) -> None:
    from .settings import (
        DEFAULT_HEADING_INTERP,
        DEFAULT_REFINE,
        DEFAULT_ROLLOUT_LEADS,
        DEFAULT_ROLLOUT_SPEEDS,
        DEFAULT_ROLLOUT_STEPS,
        DEFAULT_VALUE_READ,
        HEADING_INTERPS,
        MAX_REFINE,
        MAX_ROLLOUT_STEPS,
        VALUE_READS,
    )
    from .settings import DEFAULT_LOOKUP_MODE as DEFAULT_MODE
    from .settings import LOOKUP_MODES as MODES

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
    _add_scenario_args(sim, _controller_settings())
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
        help="GPI: how the lookup controller reads the policy (lookahead tracked best on the suite)",
    )
    sim.add_argument(
        "--no-extend",
        dest="extend",
        action="store_false",
        help="GPI lookahead: clamp errors beyond the grid instead of extending the value there",
    )
    sim.add_argument(
        "--rollout-steps",
        type=integer_arg(0, MAX_ROLLOUT_STEPS),
        default=DEFAULT_ROLLOUT_STEPS,
        metavar="N",
        help="GPI lookahead: price next errors beyond the grid by a pursuit rollout of at most N "
        f"steps (0: the value extension alone; default {DEFAULT_ROLLOUT_STEPS})",
    )
    sim.add_argument(
        "--rollout-leads",
        type=list_arg(integer_arg(0, MAX_ROLLOUT_STEPS), "integers"),
        default=DEFAULT_ROLLOUT_LEADS,
        metavar="L,..",
        help="GPI lookahead: the rollout's pursuits, one per lead L (aim at the first reference "
        "point at least L+1 steps ahead within reach), the cheapest kept (default "
        f"{','.join(map(str, DEFAULT_ROLLOUT_LEADS))})",
    )
    sim.add_argument(
        "--rollout-speeds",
        type=list_arg(number_arg(0.0, 1.0), "numbers"),
        default=DEFAULT_ROLLOUT_SPEEDS,
        metavar="F,..",
        help="GPI lookahead: the fractions of its speed the rollout's pursuit may slow to, the "
        "fastest whose next position is clearest of the guard's margin kept (1: the plain "
        f"pursuit; default {','.join(f'{f:g}' for f in DEFAULT_ROLLOUT_SPEEDS)})",
    )
    sim.add_argument(
        "--refine",
        type=integer_arg(1, MAX_REFINE),
        default=DEFAULT_REFINE,
        metavar="K",
        help="GPI lookahead: after the table's controls, search (2K-1)^2 finer ones around the "
        f"best (1: the table only; default {DEFAULT_REFINE})",
    )
    sim.add_argument(
        "--heading-interp",
        choices=HEADING_INTERPS,
        default=DEFAULT_HEADING_INTERP,
        help="GPI lookahead: read the value between heading nodes cubically (Catmull-Rom) or "
        f"linearly (default {DEFAULT_HEADING_INTERP})",
    )
    sim.add_argument(
        "--value-read",
        choices=VALUE_READS,
        default=DEFAULT_VALUE_READ,
        help="GPI lookahead: read the value V between nodes, or its continuation V - l_s with the "
        f"tracking cost l_s added exactly (default {DEFAULT_VALUE_READ})",
    )
    sim.add_argument(
        "--no-guard",
        dest="guard",
        action="store_false",
        help="GPI lookahead: do not check the true next position against obstacles and walls",
    )
    _add_resource_args(sim)
    sim.add_argument("--quiet", action="store_true", help="GPI: no solve progress on a cache miss")
    _add_shared_args(sim)
    _add_controller_args(sim)  # gpi's SolverSettings, the CEC's CECSettings (cec.registry), ...


def _add_shared_args(sim: argparse.ArgumentParser) -> None:
    """The flags of ``gpijax simulate`` that every controller reads (the risk budget)."""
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


def _add_scenario_command(sub) -> None:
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


def _add_solve(sub) -> None:
    from .settings import SolverSettings

    solve = sub.add_parser("solve", help="solve the GPI policy (or load it from the cache)")
    _add_scenario_args(solve, {"gpi": SolverSettings})
    _add_gpi_args(solve)
    _add_process_args(solve)
    solve.add_argument("--force", action="store_true", help="recompute even on a cache hit")
    solve.add_argument("--out", metavar="F.h5", help="also write the policy file here")
    solve.add_argument("--quiet", action="store_true", help="no progress output")


def _add_cache(sub) -> None:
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


def _add_files(sub) -> None:
    """``gpijax info`` (a policy file) and ``gpijax export-mdp`` (the discretized MDP)."""
    from .settings import SolverSettings

    info = sub.add_parser("info", help="print what a policy file holds")
    info.add_argument("file", metavar="F.h5")
    exp = sub.add_parser(
        "export-mdp", help="write the whole discretized MDP of a small grid to HDF5"
    )
    _add_scenario_args(exp, {"gpi": SolverSettings})
    _add_gpi_args(exp)
    exp.add_argument("--out", required=True, metavar="F.h5")


#: The subcommands' parsers, in the order of ``gpijax --help``.
COMMAND_PARSERS = (_add_simulate, _add_scenario_command, _add_solve, _add_cache, _add_files)


def build_parser() -> argparse.ArgumentParser:
    """The ``gpijax`` parser: the root options, then each subcommand (:data:`COMMAND_PARSERS`)."""
    p = _Parser(prog="gpijax", description=__doc__.splitlines()[0])
    p.set_defaults(_parser=p)
    p.add_argument("--version", action="version", version=f"gpijax {__version__}")
    sub = p.add_subparsers(dest="command", parser_class=_Parser)
    for add_command in COMMAND_PARSERS:
        add_command(sub)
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
    settings = command_settings(args)["gpi"]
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
    scenario, settings = _scenario(args), command_settings(args)["gpi"]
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


def error_line(exc: Exception, names: dict | None = None) -> str:
    """The one-line message of a library error, a settings field named by its flag (or by the
    ``--set`` item that set it, ``names``: ``(settings class, field) -> name``).

    >>> from gpijax.settings import SolverSettings
    >>> try:
    ...     SolverSettings(eval_sweeps=-1)
    ... except Exception as exc:
    ...     print(exc, "|", error_line(exc))
    eval_sweeps must be at least 0, got -1 | --eval-sweeps must be at least 0, got -1
    """
    return culprit(exc, names)


def _set_target(args, section: str, where: str):
    """The settings dataclass of ``--set SECTION.…`` on this command; a one-line error if the
    command has none of that name (or its controller failed to load)."""
    sections = args._sections
    if section in sections:
        return sections[section]
    if section in unavailable():
        get_controller(section)  # raises: "controller 'cec' is not available: ..."
    command = " ".join(filter(None, (args.command, getattr(args, "scenario_command", None))))
    have = f"its settings: {', '.join(sections)}" if sections else "it builds no settings"
    raise GpijaxError(f"{where}: `gpijax {command}` has no {section} settings ({have})")


def _unknown_field(where: str, name: str, section: str, specs: dict) -> GpijaxError:
    """The error of ``--set SECTION.NAME`` naming no field: the fields, or the closest names."""
    import difflib

    names = ", ".join(specs)
    if len(names) > 160:  # the CEC's: too many for one line
        close = difflib.get_close_matches(name, list(specs), n=3)
        names = (f"did you mean {' or '.join(close)}? " if close else "") + (
            "every field: `gpijax simulate --help`"
        )
    return GpijaxError(f"{where}: unknown field {name!r} of the {section} settings ({names})")


def _apply_set_items(args) -> None:
    """The ``--set`` items of a settings section (``gpi.eval_sweeps=3``, ``cec.horizon=5``): each
    parsed as on the field's flag and put where the flag puts its value (it wins over the flag);
    the other items stay in ``args.overrides``, the scenario's. ``args._culprits`` records which
    item set which field, so that a refused value is named by it."""
    args._culprits = {}
    if getattr(args, "_sections", None) is None:
        return
    known = set(args._sections) | set(_controller_settings()) | set(unavailable())
    scenario_items = []
    for item in args.overrides:
        key, sep, text = item.partition("=")
        section, _, name = key.strip().partition(".")
        if section not in known:
            scenario_items.append(item)
            continue
        where = f"--set {key.strip()}"
        cls = _set_target(args, section, where)
        specs = field_specs(cls)
        if not sep or not name:
            e_g = SET_EXAMPLES.get(section, (f"{section}.FIELD=5",))[0].split()[0]
            raise GpijaxError(f"--set {item!r}: expected {section}.FIELD=VALUE, e.g. {e_g}")
        if name not in specs:
            raise _unknown_field(where, name, section, specs)
        value = parse_text(specs[name], text, where)
        setattr(args, specs[name].dest(name), format_value(specs[name], value))
        args._culprits[(cls, name)] = where
    args.overrides = scenario_items


def command_settings(args: argparse.Namespace) -> dict:
    """Every settings dataclass the command of ``args`` (parsed flags) builds, by section
    (``{"gpi": SolverSettings(...), "cec": CECSettings(...)}`` for ``simulate``): its ``--set``
    items applied first (:func:`_apply_set_items`, once), each value then checked by the
    dataclass. ``gpijax`` calls it before any work, so that a bad value is refused whatever the
    controller.

    >>> command_settings(build_parser().parse_args(["solve", "--set", "gpi.tol=1e-3"]))["gpi"].tol
    0.001
    """
    if not hasattr(args, "_culprits"):
        _apply_set_items(args)
    sections = getattr(args, "_sections", {})
    return {name: settings_from_options(cls, args) for name, cls in sections.items()}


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
        command_settings(args)
        return handlers[args.command](args)
    except GpijaxError as exc:
        print(
            f"gpijax: error: {error_line(exc, getattr(args, '_culprits', None))}", file=sys.stderr
        )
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
