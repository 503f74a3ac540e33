"""The solve split over several devices (time axis, halo, padding) equals the one-device solve.

JAX fixes its CPU device count when its backend starts, so each check runs in a subprocess with
``XLA_FLAGS=--xla_force_host_platform_device_count=4``.
"""

import json
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

SCRIPT = textwrap.dedent(
    """
    import json, sys
    import numpy as np
    import jax
    from gpijax.scenario import load_scenario
    from gpijax.settings import SolverSettings
    from gpijax.solver import solve
    from gpijax.mdp_export import mdp_arrays

    assert len(jax.devices()) == 4, jax.devices()
    period_s, counts, method = float(sys.argv[1]), json.loads(sys.argv[2]), sys.argv[3]
    scenario = load_scenario(overrides=[
        'reference.kind="circle"', "reference.radius=1.5", f"reference.period_s={period_s}"
    ])
    settings = SolverSettings(res=(7, 7, 8), controls=(3, 5), tol=1e-6, method=method)
    arr = mdp_arrays(scenario, settings)
    out = {}
    base = None
    for n in counts:
        sol = solve(scenario, settings, devices=n)
        if base is None:
            base = sol
            T = base.value.shape[0]
            nxt = base.value.reshape(-1)[arr["next_index"]]
            Q = arr["stage_cost"] + arr["gamma"] * np.sum(arr["prob"] * nxt, axis=-1)  # (T, S, U)
        diff = sol.policy != base.policy
        q = np.take_along_axis(Q, sol.policy.reshape(T, -1, 1), axis=-1)[..., 0]
        out[n] = {
            "period": int(scenario.period),
            "converged": bool(sol.converged),
            "iterations": len(sol.history),
            "value_rel": float(np.max(np.abs(sol.value - base.value)) / np.abs(base.value).max()),
            "policy_diff": int(diff.sum()),
            # how far this split's actions are from greedy for the one-device value
            "greedy_gap_rel": float(np.max(q - Q.min(-1)) / np.abs(base.value).max()),
            "residual": float(sol.history[-1]["relative_residual"]),
            "gamma": float(sol.mdp.gamma),
        }
    print(json.dumps(out))
    """
)


def run_devices(period_s: float, counts: list[int], method: str) -> dict:
    env = {**os.environ, "XLA_FLAGS": "--xla_force_host_platform_device_count=4"}
    r = subprocess.run(
        [sys.executable, "-c", SCRIPT, str(period_s), json.dumps(counts), method],
        capture_output=True,
        text=True,
        env=env,
        timeout=600,
    )
    assert r.returncode == 0, r.stderr[-2000:]
    return json.loads(r.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize("period_s", [4.0, 3.5])  # T = 8 and T = 7 (prime: every split pads)
def test_split_over_devices_gives_the_one_device_solution(period_s):
    """Modified policy iteration updates every slice at once: the same arithmetic per slice on
    any split, so values to float32 rounding and the same policy."""
    res = run_devices(period_s, [1, 2, 3, 4], "mpi")
    T = res["1"]["period"]
    assert T == int(period_s / 0.5)
    for n, r in res.items():
        assert r["converged"], n
        assert r["value_rel"] < 1e-6, (n, r)
        assert r["policy_diff"] == 0, (n, r)


@pytest.mark.parametrize("period_s", [4.0, 3.5])
def test_ordered_sweeps_on_any_split_meet_the_same_bound(period_s):
    """Time-ordered sweeps run backwards through each device's block from its halo, so the
    iterates depend on the split (near-tied actions may differ); every split's solution is
    within its residual bound of V*:
    ``‖V_a − V_b‖∞ ≤ (r_a + r_b) / (1 − γ)`` (r the stopping residual, relative to ‖V‖∞ here),
    up to float32 rounding."""
    res = run_devices(period_s, [1, 2, 3, 4], "ordered")
    one = res["1"]
    for n, r in res.items():
        assert r["converged"], n
        bound = (r["residual"] + one["residual"]) / (1 - r["gamma"]) + 2e-6
        assert r["value_rel"] <= bound, (n, r, bound)
        # its actions are greedy for the one-device value up to the two values' difference
        # (Q moves by at most γ times it) and the tie rule's 1e-6 of ‖V‖∞
        assert r["greedy_gap_rel"] <= 2 * r["gamma"] * r["value_rel"] + 2e-6, (n, r)


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_two_processes_through_jax_distributed(tmp_path):
    """``gpijax solve`` in two processes on localhost (CPU collectives): process 0 writes the
    policy, process 1 writes nothing, and the policy equals a one-process solve on as many
    devices."""
    from gpijax.policy_file import load_policy

    sets = ['reference.kind="circle"', "reference.radius=1.5", "reference.period_s=3.5"]
    common = ["-m", "gpijax", "solve", "--res", "5x5x8", "--controls", "3x3", "--tol", "1e-6"]
    common += [a for s in sets for a in ("--set", s)]
    env = {
        **os.environ,
        "XLA_FLAGS": "--xla_force_host_platform_device_count=1",
        "GPIJAX_CACHE": str(tmp_path / "cache"),
    }
    port = _free_port()
    procs = [
        subprocess.Popen(
            [sys.executable, *common, "--out", str(tmp_path / f"p{i}.h5"), "--quiet"]
            + [
                "--coordinator",
                f"127.0.0.1:{port}",
                "--num-processes",
                "2",
                "--process-id",
                str(i),
            ],
            env={**env, "GPIJAX_CACHE": str(tmp_path / f"cache{i}")},
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for i in (0, 1)
    ]
    outs = [p.communicate(timeout=300) for p in procs]
    for p, (_out, err) in zip(procs, outs, strict=True):
        assert p.returncode == 0, err[-2000:]
    assert "written by process 0" in outs[1][0]
    assert (tmp_path / "p0.h5").is_file() and not (tmp_path / "p1.h5").exists()
    assert not (tmp_path / "cache1").exists()  # process 1 never writes the cache
    # one process with two devices: the same two time blocks, so the same ordered sweeps
    two_devices = {**env, "XLA_FLAGS": "--xla_force_host_platform_device_count=2"}
    one = subprocess.run(
        [sys.executable, *common, "--out", str(tmp_path / "one.h5"), "--quiet"],
        env=two_devices,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert one.returncode == 0, one.stderr[-2000:]
    a, b = load_policy(tmp_path / "p0.h5"), load_policy(tmp_path / "one.h5")
    np.testing.assert_array_equal(a.policy, b.policy)
    np.testing.assert_allclose(a.value, b.value, rtol=1e-6)
