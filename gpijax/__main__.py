"""``python -m gpijax``: the command line (:mod:`gpijax.cli`)."""

import sys

from .cli import main

if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
