import os

import numpy as np
import pytest

from gpijax.scenario import load_scenario


@pytest.fixture(scope="session", autouse=True)
def _isolated_cache_session(tmp_path_factory):
    """Session-wide, so that module-scoped fixtures (set up before any function-scoped one)
    never write to the user's cache either."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("GPIJAX_CACHE", str(tmp_path_factory.getbasetemp() / "cache"))
        yield


@pytest.fixture(autouse=True)
def _isolated_cache(tmp_path_factory, monkeypatch):
    monkeypatch.setenv("GPIJAX_CACHE", str(tmp_path_factory.getbasetemp() / "cache"))


@pytest.fixture(scope="session")
def tiny_scenario():
    """A circle reference with period 8 steps, so exact dense solutions fit in a test."""
    return load_scenario(
        overrides=['reference.kind="circle"', "reference.radius=1.5", "reference.period_s=4.0"]
    )


os.environ.setdefault("XLA_FLAGS", "--xla_force_host_platform_device_count=1")
# the CEC's NLP interpreted unless a test asks for the compiled path (tests/test_codegen.py):
# each distinct NLP compiles for seconds, and the answers are the same
os.environ.setdefault("GPIJAX_CEC_CODEGEN", "0")


def _copy_and_edit(src, dst, edit):
    """Copy the HDF5 file ``src`` to ``dst`` and apply ``edit(h5py.File)`` to the copy."""
    import shutil

    import h5py

    shutil.copyfile(src, dst)
    with h5py.File(dst, "a") as f:
        edit(f)
    return dst


@pytest.fixture
def copy_and_edit():
    """A crafted copy of a policy file: ``copy_and_edit(src, dst, edit) -> dst``."""
    return _copy_and_edit


def _assert_matches_exact(sol, V_ex, pi_ex, Q_ex, max_differing: float = 0.05) -> None:
    """A solve against an exact solution ``(V, π, Q)`` of shape ``(T, S[, U])``: converged,
    values to 1e-5 relative, and the same policy up to ties (where the actions differ, both are
    optimal under the exact Q to 1e-5, or within the solver's own tie rule, ``TIE_RTOL`` of the
    value scale ``‖V‖∞``), with fewer than ``max_differing`` of the states differing."""
    from gpijax.kernels import TIE_RTOL

    assert sol.converged
    T, S = V_ex.shape
    V = sol.value.reshape(T, S).astype(float)
    np.testing.assert_allclose(V, V_ex, rtol=1e-5, atol=1e-5 * np.abs(V_ex).max())
    pi = sol.policy.reshape(T, S)
    diff = pi != pi_ex
    q_sol = np.take_along_axis(Q_ex, pi[..., None], axis=-1)[..., 0]
    tie = TIE_RTOL * max(1.0, float(np.abs(V_ex).max()))
    np.testing.assert_allclose(q_sol[diff], Q_ex.min(axis=-1)[diff], rtol=1e-5, atol=tie)
    assert diff.mean() < max_differing


@pytest.fixture
def assert_matches_exact():
    """:func:`_assert_matches_exact` as a fixture (tests import nothing from conftest)."""
    return _assert_matches_exact
