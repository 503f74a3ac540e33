"""cec: receding-horizon certainty-equivalent control (NMPC on the error dynamics) with CasADi.

:class:`CECController` (and CasADi with it) is imported on first use, so that
:mod:`cec.registry`, which ``gpijax simulate`` loads to build its parser, stays light.
"""

from __future__ import annotations

from gpijax.lazy import lazy_attributes

#: Names imported on first use: ``name -> (module, attribute)``.
_LAZY = {
    "CECController": ("cec.controller", "CECController"),
    "CECSettings": ("cec.settings", "CECSettings"),
}


__getattr__, __dir__ = lazy_attributes(__name__, _LAZY, globals())


__all__ = ["CECController", "CECSettings"]
