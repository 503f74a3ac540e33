"""The scenario suite shipped with the package: problems to measure every controller on.

Each scenario is a commented TOML file in this folder (a table reference keeps its CSV beside it)
and can be used by name wherever a scenario file is accepted::

    gpijax scenario list
    gpijax simulate --scenario circle-offset --controller gpi

    >>> from gpijax.scenarios import SUITE, suite_path
    >>> SUITE[0], suite_path("default").name
    ('default', 'default.toml')

The first comment line of each file is its one-line description (``gpijax scenario list``).
"""

from __future__ import annotations

from pathlib import Path

HERE = Path(__file__).resolve().parent

#: Names of the suite, in the order reports list them.
SUITE: tuple[str, ...] = (
    "default",
    "circle-offset",
    "lissajous-3obs",
    "rounded-rect",
    "facing-away",
    "far-start",
    "narrow-passage",
    "disc-between",
    "corner-start",
    "agile-noisy",
    "slippery-slow",
    "warehouse-aisle",
    "room-table",
)


def suite_path(name: str) -> Path:
    """Path of the TOML file of suite scenario ``name`` (``KeyError`` if there is none)."""
    if name not in SUITE:
        raise KeyError(name)
    return HERE / f"{name}.toml"


def describe(name: str) -> str:
    """The one-line description of a suite scenario (its file's first comment line)."""
    for line in suite_path(name).read_text(encoding="utf-8").splitlines():
        if line.startswith("#"):
            text = line.lstrip("# ").strip()
            return text.split(":", 1)[1].strip() if text.startswith(f"{name}:") else text
    return ""
