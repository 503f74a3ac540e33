"""Library messages: the ``gpijax`` logger and progress callbacks (no prints in the library).

The library is quiet by default. Progress lines (of a solve, a cache hit) go to the ``gpijax``
logger at level INFO and to a *progress callback* if one is given; warnings (a cache that cannot
be written) go to the logger at level WARNING, which Python shows on stderr when no logging is
configured. The CLI passes :func:`print_progress` and prints warnings as ``gpijax: warning: ...``.

    >>> from gpijax.progress import report
    >>> lines = []
    >>> report(lines.append, "iter 1")
    >>> lines
    ['iter 1']
"""

from __future__ import annotations

import logging
import sys
from collections.abc import Callable

log = logging.getLogger("gpijax")

#: A progress callback: called with each progress line (header, one per improvement, summary).
Progress = Callable[[str], None]


def print_progress(line: str) -> None:
    """The progress callback that prints each line to stderr (what ``verbose=True`` means)."""
    print(line, file=sys.stderr, flush=True)


def progress_callback(progress: Progress | None, verbose: bool = False) -> Progress | None:
    """``progress`` as given, else :func:`print_progress` when ``verbose``, else ``None``."""
    if progress is not None:
        return progress
    return print_progress if verbose else None


def report(progress: Progress | None, line: str) -> None:
    """Log ``line`` at INFO on the ``gpijax`` logger and pass it to ``progress`` (if any)."""
    log.info(line)
    if progress is not None:
        progress(line)
