import subprocess
import sys

import numpy as np
import pytest

from gpijax import Scenario, SimpleController, run_seeds
from gpijax.cache import solve_cached
from gpijax.lookup import LookupController
from gpijax.settings import SolverSettings


def test_lookup_controller_imports_no_jax():
    code = (
        "import sys; import gpijax.lookup, gpijax.policy_file, gpijax.simulate, gpijax.cache; "
        "bad = [m for m in sys.modules if m == 'jax' or m.startswith('jax.') or m.startswith('jaxlib')]; "
        "print(bad); sys.exit(1 if bad else 0)"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr


@pytest.fixture(scope="module")
def policy():
    s = Scenario()
    tab, _ = solve_cached(s, SolverSettings(res=(11, 11, 20), controls=(6, 11)))
    return s, tab


def test_nearest_node_lookup_by_hand(policy):
    s, tab = policy
    ctrl = LookupController(tab, "nearest")
    ref = s.reference_at(7)
    # exactly on the reference at step 107 (t = 7): the node (5, 5, 10) of slice 7
    u = ctrl.control(107, ref.copy())
    np.testing.assert_allclose(u, tab.controls[tab.policy[7, 5, 5, 10]])
    ctrl.control(7, ref + np.array([5.0, 0.0, 0.0]))
    assert ctrl.clamped == 1


@pytest.mark.parametrize("mode", ["nearest", "multilinear", "lookahead"])
def test_small_grid_policy_tracks_far_better_than_baseline(policy, mode):
    s, tab = policy
    seeds = range(4)
    gpi = run_seeds(s, LookupController(tab, mode), seeds)["summary"]
    base = run_seeds(s, SimpleController(s), seeds)["summary"]
    assert gpi["tracking_error"]["mean"] < 0.5 * base["tracking_error"]["mean"]
    assert gpi["collision_steps"]["mean"] < base["collision_steps"]["mean"]
