"""The controller registry: the names ``gpijax simulate --controller`` (and the demo) accept.

A controller is registered under a name with a *factory* ``factory(scenario, options)`` that
returns a :class:`~gpijax.controllers.Controller`, optionally its *settings*, a dataclass whose
fields are declared with :mod:`gpijax.flags` (``gpijax simulate`` then has one flag per field and
``--set NAME.FIELD=VALUE``; the factory builds it with
:func:`gpijax.flags.settings_from_options`), and optionally ``add_arguments(parser)`` adding
other flags of its own. ``options`` is the parsed command line of ``gpijax simulate`` (an
:class:`argparse.Namespace`: the controller's own flags and the shared ones, ``policy``,
``contact_probability`` and ``safety``); :func:`gpijax.cli.simulate_options` gives one with
every flag at its default. ``gpi``'s settings are :class:`~gpijax.settings.SolverSettings`.

gpijax registers ``simple`` and ``gpi`` itself. Other packages register theirs through an
entry point of the group :data:`ENTRY_POINT_GROUP` (``gpijax.controllers``), named after the
controller and pointing at a callable of no arguments that calls :func:`register_controller`;
the CEC comparison module declares ``cec = "cec.registry:register"``. The entry points are
loaded on the first look-up (not by ``import gpijax``), a failing one recorded, so that
``--controller cec`` without an importable ``cec`` is a one-line error and nothing else breaks::

    >>> from gpijax.registry import controller_names, get_controller
    >>> controller_names()[:2]
    ('simple', 'gpi')
    >>> get_controller("simple").name
    'simple'
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from .errors import GpijaxError
from .flags import field_specs
from .settings import (
    DEFAULT_HEADING_INTERP,
    DEFAULT_REFINE,
    DEFAULT_ROLLOUT_LEADS,
    DEFAULT_ROLLOUT_SPEEDS,
    DEFAULT_ROLLOUT_STEPS,
    DEFAULT_VALUE_READ,
    SolverSettings,
)

#: The entry-point group other packages register their controllers through.
ENTRY_POINT_GROUP = "gpijax.controllers"

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class ControllerEntry:
    """One registered controller: its name, factory, (optional) settings dataclass and (optional)
    other flags of ``gpijax simulate``."""

    name: str
    factory: Callable[[Any, Any], Any]
    add_arguments: Callable[[Any], None] | None = None
    settings: type | None = None


_REGISTRY: dict[str, ControllerEntry] = {}
_UNAVAILABLE: dict[str, str] = {}  # entry-point name -> why it could not be loaded
_entry_points_loaded = False


def register_controller(
    name: str,
    factory: Callable[[Any, Any], Any],
    add_arguments: Callable[[Any], None] | None = None,
    settings: type | None = None,
) -> ControllerEntry:
    """Register ``factory(scenario, options) -> controller`` under ``name``.

    Args:
        name: the name ``--controller`` takes (one word).
        factory: ``factory(scenario, options)``, ``options`` the parsed ``gpijax simulate``.
        add_arguments: ``add_arguments(parser)`` adds flags of the controller's own to
            ``gpijax simulate`` (every registered controller's flags are on that parser,
            whichever ``--controller`` is chosen).
        settings: the controller's settings dataclass, every field declared with
            :mod:`gpijax.flags`: its flags are generated, and ``--set NAME.FIELD=VALUE`` sets
            a field.

    Returns:
        The entry. Registering the same entry again is a no-op; another under a taken name is
        an error.
    """
    if not isinstance(name, str) or not name or name != name.strip() or " " in name:
        raise GpijaxError(f"controller name must be a non-empty word, got {name!r}")
    if not callable(factory):
        raise GpijaxError(f"controller {name!r}: factory must be callable, got {factory!r}")
    if add_arguments is not None and not callable(add_arguments):
        raise GpijaxError(f"controller {name!r}: add_arguments must be callable or None")
    if settings is not None:
        try:
            field_specs(settings)
        except TypeError as exc:  # not a dataclass, or a field without its flag spec
            raise GpijaxError(f"controller {name!r}: settings: {exc}") from None
    entry = ControllerEntry(name, factory, add_arguments, settings)
    old = _REGISTRY.get(name)
    if old is not None:
        if old == entry:
            return old
        raise GpijaxError(f"controller {name!r} is already registered (by {old.factory!r})")
    _REGISTRY[name] = entry
    _UNAVAILABLE.pop(name, None)
    return entry


def load_entry_points() -> None:
    """Load the controllers registered through :data:`ENTRY_POINT_GROUP` (once).

    A plugin that fails to load is recorded, not raised: it is reported only when its
    controller is asked for (:func:`get_controller`).
    """
    global _entry_points_loaded
    if _entry_points_loaded:
        return
    _entry_points_loaded = True
    from importlib.metadata import entry_points

    for ep in entry_points(group=ENTRY_POINT_GROUP):
        if ep.name in _REGISTRY:
            continue
        try:
            ep.load()()
        except Exception as exc:  # a broken plugin must not break the other controllers
            reason = " ".join(f"{type(exc).__name__}: {exc}".split())
            _UNAVAILABLE[ep.name] = f"entry point {ep.value!r} failed to load ({reason})"
            log.debug("controller %s unavailable: %s", ep.name, _UNAVAILABLE[ep.name])


def controller_names() -> tuple[str, ...]:
    """The registered controllers' names, in registration order (built-ins first)."""
    load_entry_points()
    return tuple(_REGISTRY)


def controllers() -> tuple[ControllerEntry, ...]:
    """The registered controllers, in registration order (built-ins first)."""
    load_entry_points()
    return tuple(_REGISTRY.values())


def unavailable() -> dict[str, str]:
    """Controllers declared by an entry point that failed to load: ``name -> why``."""
    load_entry_points()
    return dict(_UNAVAILABLE)


def get_controller(name: str) -> ControllerEntry:
    """The controller registered as ``name``; a one-line :class:`GpijaxError` if there is none."""
    load_entry_points()
    try:
        return _REGISTRY[name]
    except (KeyError, TypeError):
        pass
    if name in _UNAVAILABLE:
        raise GpijaxError(f"controller {name!r} is not available: {_UNAVAILABLE[name]}")
    raise GpijaxError(f"unknown controller {name!r} (choose from {', '.join(_REGISTRY)})")


def build_controller(name: str, scenario, options):
    """Build the controller ``name`` for ``scenario`` from ``options`` (parsed flags)."""
    return get_controller(name).factory(scenario, options)


# ----------------------------------------------------------------------------- built-ins


def _make_simple(scenario, options):
    from .controllers import SimpleController

    return SimpleController(scenario)


def _make_gpi(scenario, options):
    """The lookup controller of ``--policy``, else of the cached (or freshly solved) policy."""
    from .lookup import LookupController
    from .policy_file import load_policy

    if options.policy:
        policy = load_policy(options.policy, scenario=scenario)
    else:
        from .cache import solve_cached
        from .progress import print_progress

        policy, _ = solve_cached(
            scenario,
            SolverSettings.from_options(options),
            max_memory_gib=options.max_memory,
            devices=options.devices,
            progress=None if getattr(options, "quiet", False) else print_progress,
        )
    return LookupController(
        policy,
        mode=options.lookup,
        extend=options.extend,
        guard=options.guard,
        rollout_steps=getattr(options, "rollout_steps", DEFAULT_ROLLOUT_STEPS),
        rollout_leads=getattr(options, "rollout_leads", DEFAULT_ROLLOUT_LEADS),
        rollout_speeds=getattr(options, "rollout_speeds", DEFAULT_ROLLOUT_SPEEDS),
        refine=getattr(options, "refine", DEFAULT_REFINE),
        heading_interp=getattr(options, "heading_interp", DEFAULT_HEADING_INTERP),
        value_read=getattr(options, "value_read", DEFAULT_VALUE_READ),
        contact_probability=options.contact_probability,
        safety=options.safety,
    )


register_controller("simple", _make_simple)
register_controller("gpi", _make_gpi, settings=SolverSettings)
