"""Compiled NLP functions: CasADi's generated C code, built once per NLP and cached on disk.

CasADi evaluates an SX NLP (objective, constraints, their derivatives and the Hessian of the
Lagrangian) in its virtual machine. For the CEC's small NLP that interpreter is a large share of
fatrop's time per iteration, so :func:`compiled_nlpsol` writes the solver's functions as C
(the oracle and every derivative function the plugin asked for, as
``Function.generate_dependencies`` does), compiles them with the system C compiler into a shared
library and builds the solver on it (``nlpsol(name, plugin, "lib.so", opts)``, CasADi's documented
code-generation route).

The library lives under the gpijax cache (:func:`gpijax.cache.cache_dir`, folder ``cec``) named by
the SHA-256 of the C source, the compiler's version line and the flags, so a later process with
the same NLP (same scenario, settings and CasADi) reuses it; it is written atomically. Where no C
compiler is found, or compiling fails, the interpreted solver is returned and a warning logged:
the answers are the same, only slower.

``GPIJAX_CEC_CODEGEN=0`` switches the compiled path off wherever ``CECSettings.codegen`` is left
at ``None`` (auto); ``$CC`` picks the compiler (default ``cc``).
"""

from __future__ import annotations

import hashlib
import logging
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import casadi as ca

from gpijax.errors import GpijaxError

log = logging.getLogger(__name__)

#: Compiler flags of the shared library (portable: no ``-march=native``, so a cache folder
#: shared between machines stays valid).
FLAGS = ("-O2", "-fPIC", "-shared")
#: Longest a compile may take (s) before the interpreted solver is used instead.
COMPILE_TIMEOUT_S = 300


def codegen_enabled(setting: bool | None) -> bool:
    """``CECSettings.codegen``: ``True``/``False`` as given; ``None`` (auto) is on unless
    ``$GPIJAX_CEC_CODEGEN`` is ``0``."""
    if setting is not None:
        return bool(setting)
    return os.environ.get("GPIJAX_CEC_CODEGEN", "1").strip() not in ("0", "false", "no", "off")


def _compiler() -> list[str] | None:
    cc = os.environ.get("CC", "cc").split()
    return cc if cc and shutil.which(cc[0]) else None


def _version(cc: list[str]) -> str:
    try:
        out = subprocess.run([*cc, "--version"], capture_output=True, text=True, timeout=30)
        return out.stdout.splitlines()[0] if out.stdout else ""
    except (OSError, subprocess.SubprocessError):
        return ""


def c_source(solver: ca.Function, name: str) -> str:
    """The C source of ``solver``'s NLP functions (what ``generate_dependencies`` writes)."""
    gen = ca.CodeGenerator(f"{name}.c", {})
    gen.add(solver.oracle())
    for fname in solver.get_function():
        gen.add(solver.get_function(fname))
    with tempfile.TemporaryDirectory() as tmp:
        path = gen.generate(tmp + os.sep)
        return Path(path).read_text()


def library_path(source: str, cc: list[str]) -> Path:
    """Where the compiled library of ``source`` is cached."""
    from gpijax.cache import cache_dir

    key = hashlib.sha256("\n".join([source, " ".join(cc), _version(cc), *FLAGS]).encode())
    return cache_dir() / "cec" / f"nlp-{key.hexdigest()[:24]}.so"


def _build(source: str, cc: list[str], target: Path) -> None:
    from gpijax.fileio import atomic_path

    with tempfile.TemporaryDirectory() as tmp:
        src = Path(tmp) / "nlp.c"
        src.write_text(source)
        with atomic_path(target, ext=".so") as out:
            subprocess.run(
                [*cc, *FLAGS, str(src), "-o", str(out)],
                check=True,
                capture_output=True,
                text=True,
                timeout=COMPILE_TIMEOUT_S,
            )


def compiled_nlpsol(name: str, plugin: str, nlp: dict, opts: dict) -> tuple[ca.Function, bool]:
    """``nlpsol(name, plugin, nlp, opts)`` on compiled C functions where possible.

    Returns ``(solver, compiled)``; ``compiled`` is False when it fell back to the interpreted
    solver (no compiler, or the compile failed: logged as a warning).
    """
    solver = ca.nlpsol(name, plugin, nlp, opts)
    cc = _compiler()
    if cc is None:
        log.warning(
            "no C compiler (%s): the CEC's NLP runs interpreted", os.environ.get("CC", "cc")
        )
        return solver, False
    source = c_source(solver, name)
    target = library_path(source, cc)
    try:
        if not target.exists():
            _build(source, cc, target)
        return ca.nlpsol(name, plugin, str(target), opts), True
    except (OSError, subprocess.SubprocessError, RuntimeError, GpijaxError) as exc:
        why = getattr(exc, "stderr", None) or str(exc)
        log.warning(
            "compiling the CEC's NLP failed (%s): it runs interpreted", " ".join(why.split())[:200]
        )
        return solver, False
