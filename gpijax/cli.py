"""The ``gpijax`` command line: a thin layer over the public functions.

Bad input of any kind prints one line ``gpijax: error: ...`` and exits with status 2: arguments
are checked by type and range when parsed, output paths (extension, folder writable, not a
directory) before any work, sizes before any allocation. Anything else is a bug: it keeps its
traceback, after a one-line hint.
"""

from __future__ import annotations

import argparse
import json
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
)

CONTROLLERS = ("simple", "gpi", "cec")
MAX_SEEDS = 10_000
MAX_HORIZON = 1000


def _number(lo: float | None = None, hi: float | None = None, lo_open: bool = False):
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


def _integer(lo: int, hi: int):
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
    def error(self, message: str):  # one line, exit 2, no usage dump
        self.exit(2, f"gpijax: error: {message}\n")


def _add_scenario_args(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--scenario",
        metavar="NAME|FILE",
        help="a suite scenario by name (`gpijax scenario list`) or a TOML file (default: `default`)",
    )
    p.add_argument(
        "--preset", choices=("seed", "tuned"), help="cost preset (default: the scenario's)"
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
    from .settings import MAX_EVAL_SWEEPS, MAX_ITER, SolverSettings

    d = SolverSettings()
    p.add_argument("--res", default=d.res_str, help=f"error grid NXxNYxNTH (default {d.res_str})")
    p.add_argument(
        "--controls", default=d.controls_str, help=f"control grid NVxNW (default {d.controls_str})"
    )
    p.add_argument(
        "--extent",
        type=_number(0.0, lo_open=True),
        default=d.extent,
        help=f"grid half-width E in metres (default {d.extent})",
    )
    p.add_argument(
        "--transition",
        choices=("interp", "gaussian"),
        default=d.transition,
        help=f"transition model (default {d.transition})",
    )
    p.add_argument(
        "--eval-sweeps",
        type=_integer(0, MAX_EVAL_SWEEPS),
        default=d.eval_sweeps,
        help="policy-evaluation sweeps per improvement",
    )
    p.add_argument(
        "--tol",
        type=_number(0.0, lo_open=True),
        default=d.tol,
        help="relative sup-norm Bellman residual tolerance",
    )
    p.add_argument(
        "--max-iter", type=_integer(1, MAX_ITER), default=d.max_iter, help="maximum improvements"
    )
    p.add_argument(
        "--obstacle-cost",
        type=_number(0.0),
        default=d.obstacle_cost,
        help="stage cost of a node outside the free space",
    )
    p.add_argument(
        "--obstacle-margin",
        type=_number(0.0),
        default=d.obstacle_margin,
        help="grow the obstacles by this margin (m) in the stage cost",
    )
    p.add_argument(
        "--max-memory",
        type=_number(0.0, lo_open=True),
        default=None,
        metavar="GIB",
        help="refuse to solve when the estimated peak exceeds this (default: available memory)",
    )


def _settings_from_args(args):
    from .settings import SolverSettings

    return SolverSettings.from_strings(
        res=args.res,
        controls=args.controls,
        extent=args.extent,
        transition=args.transition,
        eval_sweeps=args.eval_sweeps,
        tol=args.tol,
        max_iter=args.max_iter,
        obstacle_cost=args.obstacle_cost,
        obstacle_margin=args.obstacle_margin,
    )


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="gpijax", description=__doc__.splitlines()[0])
    p.add_argument("--version", action="version", version=f"gpijax {__version__}")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)

    sim = sub.add_parser("simulate", help="run a controller in closed loop and score it")
    sim.add_argument("--controller", choices=CONTROLLERS, default="simple")
    _add_scenario_args(sim)
    sim.add_argument(
        "--seeds", type=_integer(1, MAX_SEEDS), default=1, help="run seeds 0..N-1 (default 1)"
    )
    sim.add_argument("--json", metavar="OUT", help="write per-seed scores and summary as JSON")
    sim.add_argument("--plot", metavar="OUT.png", help="plot the episode of seed 0")
    sim.add_argument("--animate", metavar="OUT.gif", help="animate the episode of seed 0")
    sim.add_argument(
        "--policy", metavar="F.h5", help="GPI: policy file to serve (else cache, else solve)"
    )
    sim.add_argument(
        "--lookup",
        choices=("nearest", "multilinear", "lookahead"),
        default="lookahead",
        help="GPI: how the lookup controller reads the policy (default lookahead: tracked best, see README)",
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
    sim.add_argument(
        "--horizon", type=_integer(1, MAX_HORIZON), default=None, help="CEC: horizon N"
    )
    sim.add_argument("--solver", default="ipopt", help="CEC: NLP solver (ipopt, sqpmethod)")
    sim.add_argument(
        "--terminal",
        choices=("none", "quadratic", "gpi"),
        default="none",
        help="CEC: terminal cost",
    )
    sim.add_argument(
        "--margin",
        type=_number(0.0),
        default=None,
        help="CEC: obstacle safety margin in metres",
    )

    scn = sub.add_parser("scenario", help="show the resolved scenario")
    scn_sub = scn.add_subparsers(dest="scenario_command", required=True, parser_class=_Parser)
    show = scn_sub.add_parser("show", help="print the resolved scenario as TOML")
    _add_scenario_args(show)
    scn_sub.add_parser("list", help="list the scenario suite shipped with the package")

    solve = sub.add_parser("solve", help="solve the GPI policy (or load it from the cache)")
    _add_scenario_args(solve)
    _add_gpi_args(solve)
    solve.add_argument("--force", action="store_true", help="recompute even on a cache hit")
    solve.add_argument("--out", metavar="F.h5", help="also write the policy file here")
    solve.add_argument("--quiet", action="store_true", help="no progress output")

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
    from .scenario import load_scenario, scenario_warnings

    scenario = load_scenario(args.scenario, overrides=args.overrides, preset=args.preset)
    for line in scenario_warnings(scenario):
        print(f"gpijax: warning: {line}", file=sys.stderr)
    return scenario


def _print_table(name: str, result: dict) -> None:
    from .scores import SCORE_NAMES

    n = len(result["runs"])
    print(f"controller {name}, {n} seed{'s' if n != 1 else ''}")
    print(f"  {'score':<16}{'mean':>12}{'± ci95':>10}")
    for key in SCORE_NAMES:
        s = result["summary"][key]
        print(f"  {key:<16}{s['mean']:>12.3f}{s['ci95']:>10.3f}")
    for key in result["summary"]:  # controller statistics (clamped steps, solver failures, ...)
        if key not in SCORE_NAMES:
            s = result["summary"][key]
            print(f"  {key:<16}{s['mean']:>12.3f}{s['ci95']:>10.3f}")


def make_controller(args, scenario):
    """Build the controller named by ``args.controller`` (GPI solves or loads its policy first)."""
    if args.controller == "simple":
        from .controllers import SimpleController

        return SimpleController(scenario)
    if args.controller == "gpi":
        from .lookup import LookupController, load_policy

        if args.policy:
            policy = load_policy(args.policy, scenario=scenario)
        else:
            from .cache import solve_cached

            policy, _ = solve_cached(
                scenario, _settings_from_args(args), max_memory_gib=args.max_memory
            )
        return LookupController(policy, mode=args.lookup, extend=args.extend, guard=args.guard)
    from cec import CECController, CECSettings

    kw = {"solver": args.solver, "terminal": args.terminal}
    if args.horizon is not None:
        kw["horizon"] = args.horizon
    if args.margin is not None:
        kw["margin"] = args.margin
    settings = CECSettings(**kw)
    return CECController(scenario, settings, policy_file=args.policy)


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
    from .scenario import dumps_toml
    from .simulate import run_seeds, simulate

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
        atomic_write_text(args.json, json.dumps(doc, indent=2))
    if args.plot or args.animate:
        ep = simulate(scenario, ctrl, seed=0)
        if args.plot:
            from .plots import plot_episodes

            plot_episodes({args.controller: ep}, scenario, args.plot)
        if args.animate:
            from .plots import animate_episode

            animate_episode(ep, scenario, args.animate)
    return 0


def cmd_scenario(args) -> int:
    from .scenario import dumps_toml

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

    _, path = solve_cached(
        scenario,
        settings,
        force=args.force,
        out=args.out,
        verbose=not args.quiet,
        max_memory_gib=args.max_memory,
    )
    print(f"policy: {path if path is not None else '(not cached, see the warning)'}")
    if args.out:
        print(f"written: {args.out}")
    return 0


def cmd_info(args) -> int:
    from .lookup import describe_policy_file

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
    handlers = {
        "simulate": cmd_simulate,
        "scenario": cmd_scenario,
        "solve": cmd_solve,
        "info": cmd_info,
        "export-mdp": cmd_export,
    }
    try:
        return handlers[args.command](args)
    except GpijaxError as exc:
        line = " ".join(str(exc).split())  # one line, whatever the message held
        print(f"gpijax: error: {line}", file=sys.stderr)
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
