import os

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
