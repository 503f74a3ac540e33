"""The public API: curated names on the package, lazy JAX, the README's example, provenance."""

import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import gpijax

README = Path(__file__).resolve().parent.parent / "README.md"
#: the public names and where each is defined: ``name -> (module, attribute)``
NAMES = {
    "Scenario": ("gpijax.scenario", "Scenario"),
    "load_scenario": ("gpijax.scenario", "load_scenario"),
    "SolverSettings": ("gpijax.settings", "SolverSettings"),
    "solve": ("gpijax.solver", "solve"),
    "solve_cached": ("gpijax.cache", "solve_cached"),
    "load_policy": ("gpijax.policy_file", "load_policy"),
    "write_policy": ("gpijax.policy_file", "write_policy"),
    "LookupController": ("gpijax.lookup", "LookupController"),
    "simulate": ("gpijax.simulation", "simulate"),
    "run_seeds": ("gpijax.simulation", "run_seeds"),
    "SimpleController": ("gpijax.controllers", "SimpleController"),
    "SUITE": ("gpijax.scenarios", "SUITE"),
    "Solution": ("gpijax.solution", "Solution"),
    "PolicyTable": ("gpijax.policy_file", "PolicyTable"),
    "DEFAULT_MODE": ("gpijax.settings", "DEFAULT_LOOKUP_MODE"),
}


def _loaded(code: str, prefixes=("jax", "jaxlib")) -> list[str]:
    """The modules under ``prefixes`` that ``code`` imports, in a fresh interpreter."""
    probe = (
        f"import sys; {code}; "
        f"print([m for m in sys.modules if m.split('.')[0] in {tuple(prefixes)!r}])"
    )
    r = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    return eval(r.stdout.strip().splitlines()[-1])


def test_import_gpijax_imports_no_jax():
    assert _loaded("import gpijax", ("jax", "jaxlib", "matplotlib", "h5py", "scipy")) == []
    lookup_path = (
        "import gpijax; gpijax.LookupController; gpijax.load_policy; gpijax.write_policy; "
        "gpijax.solve_cached; gpijax.simulate; gpijax.Solution; gpijax.SolverSettings"
    )
    assert _loaded(lookup_path) == []
    assert _loaded("import gpijax; gpijax.solve") != []  # the solver does import it


def test_public_names():
    """Each public name is the object of the module that defines it (lazy or not)."""
    import importlib

    for name, (module, attr) in NAMES.items():
        assert name in gpijax.__all__ and name in dir(gpijax)
        assert getattr(gpijax, name) is getattr(importlib.import_module(module), attr), name
    assert gpijax.DEFAULT_MODE in gpijax.MODES
    with pytest.raises(AttributeError):
        gpijax.no_such_name  # noqa: B018


def test_one_set_of_defaults():
    import inspect

    from gpijax.cli import build_parser
    from gpijax.lookup import DEFAULT_MODE, LookupController

    assert inspect.signature(LookupController).parameters["mode"].default == DEFAULT_MODE
    args = build_parser().parse_args(["simulate"])
    assert args.lookup == DEFAULT_MODE and args.extend and args.guard
    assert args.res == gpijax.SolverSettings().res_str
    for fn in (gpijax.solve, gpijax.solve_cached):
        params = inspect.signature(fn).parameters
        assert params["verbose"].default is False and params["progress"].default is None


def readme_example() -> str:
    text = README.read_text(encoding="utf-8")
    section = text.split("## Python API", 1)[1].split("\n## ", 1)[0]
    blocks = re.findall(r"```python\n(.*?)```", section, flags=re.S)
    assert blocks, "README's Python API section has no python block"
    return blocks[0]


def test_readme_python_example_runs(tmp_path, monkeypatch, capsys):
    code = readme_example()
    assert len(code.strip().splitlines()) <= 12
    monkeypatch.chdir(tmp_path)
    ns: dict = {}
    exec(compile(code, "README.md", "exec"), ns)
    assert capsys.readouterr().err == ""  # quiet by default
    assert (tmp_path / "policy.h5").is_file()
    sol = ns["solution"]
    assert sol.scenario == ns["scenario"] and sol.settings == ns["settings"]
    assert ns["table"].content_hash == sol.content_hash
    # the summary is the mean of the four runs; run 0 is the episode of seed 0 (served from the
    # file as from memory), whose tracking error is Σ_k ‖(p_k − r_k, wrap(θ_k − α_k))‖, k ≥ 1
    ep, result = ns["episode"], ns["result"]
    assert ep.states.shape == ep.references.shape == (241, 3)
    runs = [r["tracking_error"] for r in result["runs"]]
    assert [r["seed"] for r in result["runs"]] == [0, 1, 2, 3]
    assert result["summary"]["tracking_error"]["mean"] == pytest.approx(sum(runs) / 4, rel=1e-14)
    assert runs[0] == ep.scores["tracking_error"]
    d = ep.states[1:] - ep.references[1:]
    dth = (d[:, 2] + np.pi) % (2 * np.pi) - np.pi
    by_hand = float(np.sum(np.sqrt(d[:, 0] ** 2 + d[:, 1] ** 2 + dth**2)))
    assert ep.scores["tracking_error"] == pytest.approx(by_hand, rel=1e-12)


def test_solution_served_from_memory_as_from_file(tmp_path, tiny_scenario):
    settings = gpijax.SolverSettings(res=(5, 5, 8), controls=(3, 3))
    lines = []
    sol = gpijax.solve(tiny_scenario, settings, progress=lines.append)
    assert lines and "iter" in lines[1]  # progress through the callback
    path = gpijax.write_policy(tmp_path / "p.h5", sol)
    # the old signature still works, and must agree with the solution's provenance
    gpijax.write_policy(tmp_path / "q.h5", sol, tiny_scenario, settings)
    with pytest.raises(gpijax.GpijaxError, match="differ"):
        gpijax.write_policy(tmp_path / "r.h5", sol, tiny_scenario.with_preset("seed"), settings)
    tab = gpijax.load_policy(path, scenario=tiny_scenario, settings=settings)
    assert tab.settings == settings and tab.content_hash == sol.content_hash
    mem, disk = gpijax.LookupController(sol), gpijax.LookupController(tab)
    a = gpijax.simulate(tiny_scenario, mem, seed=3, steps=20)
    b = gpijax.simulate(tiny_scenario, disk, seed=3, steps=20)
    np.testing.assert_array_equal(a.states, b.states)
    with pytest.raises(TypeError, match="PolicyTable or a Solution"):
        gpijax.LookupController(sol.policy)


def test_library_errors_name_fields_the_cli_names_flags(capsys):
    from gpijax.cli import main

    with pytest.raises(gpijax.GpijaxError, match=r"^res: NTH must be at least 3") as info:
        gpijax.SolverSettings(res=(7, 7, 2))
    assert info.value.field == "res"
    with pytest.raises(gpijax.GpijaxError, match=r"^max_iter must be at least 1"):
        gpijax.SolverSettings(max_iter=0)
    with pytest.raises(gpijax.GpijaxError, match=r"^controls '3y3'"):
        gpijax.SolverSettings.from_strings(res="7x7x8", controls="3y3")
    assert main(["solve", "--res", "7x7x2"]) == 2
    assert capsys.readouterr().err.startswith("gpijax: error: --res: NTH must be at least 3")
