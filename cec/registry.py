"""The CEC in gpijax's controller registry: ``gpijax simulate --controller cec``.

Loaded through the entry point ``cec = "cec.registry:register"`` of the group
``gpijax.controllers`` (pyproject.toml, :mod:`gpijax.registry`): :func:`register` adds the
factory and the settings :class:`~cec.CECSettings`, whose fields give the CEC's flags of
``gpijax simulate`` (``--horizon``, ``--solver``, ``--terminal``, ``--margin``, ...; each field's
help, range and choices are in :mod:`cec.settings`) and ``--set cec.FIELD=VALUE``. The flags
shared with the GPI controller (``--policy``, ``--contact-probability``, ``--no-safety``) are
gpijax's. Nothing here imports CasADi: the controller is imported when one is built.
"""

from __future__ import annotations

from gpijax.flags import settings_from_options as _settings_from_options
from gpijax.registry import register_controller

from .settings import MAX_HORIZON, CECSettings

__all__ = ["MAX_HORIZON", "make_controller", "register", "settings_from_options"]


def settings_from_options(options) -> CECSettings:
    """The :class:`~cec.CECSettings` of parsed flags (every field's flag, at its default unless
    given; ``contact_probability`` and ``safety`` from the shared flags)."""
    return _settings_from_options(CECSettings, options)


def make_controller(scenario, options):
    """The CEC of parsed flags (``--policy``: the policy file of ``--terminal gpi``/``gpi-table``)."""
    from .controller import CECController

    return CECController(scenario, settings_from_options(options), policy_file=options.policy)


def register() -> None:
    """Register ``cec`` (the entry point's target)."""
    register_controller("cec", make_controller, settings=CECSettings)
