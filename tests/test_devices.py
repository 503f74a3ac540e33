"""The solve split over several devices (time axis, halo, padding) equals the one-device solve.

JAX fixes its CPU device count when its backend starts, so each check runs in a subprocess with
``XLA_FLAGS=--xla_force_host_platform_device_count=4``.
"""

import json
import os
import subprocess
import sys
import textwrap

import pytest

SCRIPT = textwrap.dedent(
    """
    import json, sys
    import numpy as np
    import jax
    from gpijax.scenario import load_scenario
    from gpijax.settings import SolverSettings
    from gpijax.solver import solve

    assert len(jax.devices()) == 4, jax.devices()
    period_s, counts = float(sys.argv[1]), json.loads(sys.argv[2])
    scenario = load_scenario(overrides=[
        'reference.kind="circle"', "reference.radius=1.5", f"reference.period_s={period_s}"
    ])
    settings = SolverSettings(res=(7, 7, 8), controls=(3, 5), tol=1e-6)
    out = {}
    base = None
    for n in counts:
        sol = solve(scenario, settings, devices=n)
        if base is None:
            base = sol
        diff = sol.policy != base.policy
        out[n] = {
            "period": int(scenario.period),
            "converged": bool(sol.converged),
            "iterations": len(sol.history),
            "value_rel": float(np.max(np.abs(sol.value - base.value)) / np.abs(base.value).max()),
            "policy_diff": int(diff.sum()),
        }
    print(json.dumps(out))
    """
)


def run_devices(period_s: float, counts: list[int]) -> dict:
    env = {**os.environ, "XLA_FLAGS": "--xla_force_host_platform_device_count=4"}
    r = subprocess.run(
        [sys.executable, "-c", SCRIPT, str(period_s), json.dumps(counts)],
        capture_output=True,
        text=True,
        env=env,
        timeout=600,
    )
    assert r.returncode == 0, r.stderr[-2000:]
    return json.loads(r.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize("period_s", [4.0, 3.5])  # T = 8 and T = 7 (prime: every split pads)
def test_split_over_devices_gives_the_one_device_solution(period_s):
    res = run_devices(period_s, [1, 2, 3, 4])
    T = res["1"]["period"]
    assert T == int(period_s / 0.5)
    for n, r in res.items():
        assert r["converged"], n
        # the same arithmetic per slice: values to float32 rounding, the same policy
        assert r["value_rel"] < 1e-6, (n, r)
        assert r["policy_diff"] == 0, (n, r)
