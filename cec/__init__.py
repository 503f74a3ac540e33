"""cec: receding-horizon certainty-equivalent control (NMPC on the error dynamics) with CasADi.

:class:`CECController` (and CasADi with it) is imported on first use, so that
:mod:`cec.registry`, which ``gpijax simulate`` loads to build its parser, stays light.
"""

from __future__ import annotations

import importlib

#: Names imported on first use: ``name -> (module, attribute)``.
_LAZY = {
    "CECController": ("cec.controller", "CECController"),
    "CECSettings": ("cec.settings", "CECSettings"),
}


def __getattr__(name: str):
    try:
        module, attr = _LAZY[name]
    except KeyError:
        raise AttributeError(f"module 'cec' has no attribute {name!r}") from None
    value = getattr(importlib.import_module(module), attr)
    globals()[name] = value  # import once
    return value


def __dir__():
    return sorted(set(globals()) | set(_LAZY))


__all__ = ["CECController", "CECSettings"]
