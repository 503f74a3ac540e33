"""The persistent compilation cache: a second process loads the solver's programs, same result."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np

CHILD = """
import json, sys
import numpy as np
import jax.monitoring
hits = []
jax.monitoring.register_event_listener(
    lambda name, **kw: hits.append(name) if name == "/jax/compilation_cache/cache_hits" else None
)
from gpijax import Scenario, SolverSettings, solve
from gpijax.compile_cache import compile_cache_dir
sol = solve(Scenario(), SolverSettings(res=(5, 5, 6), controls=(3, 3)))
np.save(sys.argv[1], np.concatenate([sol.value.ravel(), sol.policy.ravel().astype(float)]))
print(json.dumps({"hits": len(hits), "dir": str(compile_cache_dir())}))
"""


def _run(tmp_path, name: str, env: dict) -> tuple[dict, np.ndarray]:
    out = tmp_path / f"{name}.npy"
    r = subprocess.run(
        [sys.executable, "-c", CHILD, str(out)],
        env={**os.environ, **env},
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, r.stderr[-2000:]
    return json.loads(r.stdout.strip().splitlines()[-1]), np.load(out)


def test_second_process_loads_programs_and_solves_identically(tmp_path):
    env = {"GPIJAX_CACHE": str(tmp_path / "cache"), "GPIJAX_XLA_CACHE": ""}
    first, a = _run(tmp_path, "first", env)
    assert first["dir"] == str(tmp_path / "cache" / "xla")
    assert first["hits"] == 0
    assert any((tmp_path / "cache" / "xla").iterdir())  # programs written
    second, b = _run(tmp_path, "second", env)
    # at least the improvement sweep loaded (the default ordered solve evaluates nothing apart)
    assert second["hits"] >= 1
    assert np.array_equal(a, b)


def test_off_writes_nothing(tmp_path):
    env = {"GPIJAX_CACHE": str(tmp_path / "cache"), "GPIJAX_XLA_CACHE": "off"}
    rec, _ = _run(tmp_path, "off", env)
    assert rec["dir"] == "None" and rec["hits"] == 0
    assert not (tmp_path / "cache" / "xla").exists()
