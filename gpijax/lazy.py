"""Names a package imports on first use (PEP 562 module ``__getattr__``).

Both :mod:`gpijax` and :mod:`cec` keep their heavy parts (JAX, CasADi, h5py) out of their
``import``: a table ``name -> (module, attribute)`` says where each lazy name lives, and
:func:`lazy_attributes` builds the package's ``__getattr__`` and ``__dir__`` from it.

Example::

    >>> import gpijax
    >>> "solve" in dir(gpijax), gpijax.solve.__module__   # imported here, on first use
    (True, 'gpijax.solver')
"""

from __future__ import annotations

import importlib
from collections.abc import Callable


def lazy_attributes(
    package: str, table: dict[str, tuple[str, str]], namespace: dict
) -> tuple[Callable[[str], object], Callable[[], list[str]]]:
    """``(__getattr__, __dir__)`` for ``package`` whose names in ``table`` import on first use.

    Args:
        package: the package's name (for the error message).
        table: ``name -> (module, attribute)``; read at each lookup, so entries added later count.
        namespace: the package's ``globals()``; a name, once imported, is stored there.

    Returns:
        The two functions to assign to the package's ``__getattr__`` and ``__dir__``.
    """

    def __getattr__(name: str):
        try:
            module, attr = table[name]
        except KeyError:
            raise AttributeError(f"module {package!r} has no attribute {name!r}") from None
        value = getattr(importlib.import_module(module), attr)
        namespace[name] = value  # import once
        return value

    def __dir__() -> list[str]:
        return sorted(set(namespace) | set(table))

    return __getattr__, __dir__
