"""The CEC in gpijax's controller registry: ``gpijax simulate --controller cec``.

Loaded through the entry point ``cec = "cec.registry:register"`` of the group
``gpijax.controllers`` (pyproject.toml, :mod:`gpijax.registry`): :func:`register` adds the
factory and the CEC-only flags (``--horizon``, ``--solver``, ``--terminal``, ``--margin``, their
choices :data:`cec.settings.SOLVERS` and :data:`cec.settings.TERMINALS`). The flags shared with
the GPI controller (``--policy``, ``--contact-probability``, ``--no-safety``) are gpijax's.
Nothing here imports CasADi: the controller is imported when one is built.
"""

from __future__ import annotations

from gpijax.cli import integer_arg, number_arg
from gpijax.registry import register_controller

from .settings import SOLVERS, TERMINALS

#: The largest ``--horizon`` the CLI accepts.
MAX_HORIZON = 1000


def add_arguments(p) -> None:
    """The CEC's own flags of ``gpijax simulate`` (unset: :class:`~cec.CECSettings`' defaults)."""
    p.add_argument(
        "--horizon", type=integer_arg(1, MAX_HORIZON), default=None, help="CEC: horizon N"
    )
    p.add_argument(
        "--solver",
        choices=SOLVERS,
        default=None,
        help="CEC: NLP solver (default: CECSettings', fatrop)",
    )
    p.add_argument(
        "--terminal",
        choices=TERMINALS,
        default=None,
        help="CEC: terminal cost (default: CECSettings', quadratic; gpi: the hybrid, a smooth fit "
        "of the obstacle-free GPI value; gpi-table: --policy's value table)",
    )
    p.add_argument(
        "--margin",
        type=number_arg(0.0),
        default=None,
        help="CEC: a fixed obstacle margin m_0 in metres (default: sized from the noise by "
        "--contact-probability)",
    )


def settings_from_options(options):
    """The :class:`~cec.CECSettings` of parsed flags: the ones given, the rest the defaults."""
    from .settings import CECSettings

    kw = {
        k: getattr(options, k)
        for k in ("solver", "terminal", "horizon", "margin")
        if getattr(options, k) is not None
    }
    return CECSettings(**kw, contact_probability=options.contact_probability, safety=options.safety)


def make_controller(scenario, options):
    """The CEC of parsed flags (``--policy``: the policy file of ``--terminal gpi``/``gpi-table``)."""
    from .controller import CECController

    return CECController(scenario, settings_from_options(options), policy_file=options.policy)


def register() -> None:
    """Register ``cec`` (the entry point's target)."""
    register_controller("cec", make_controller, add_arguments)
