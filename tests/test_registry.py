"""The controller registry (gpijax.registry): gpijax works without cec, cec plugs in."""

import ast
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

import gpijax
from gpijax import registry
from gpijax.errors import GpijaxError

ROOT = Path(gpijax.__file__).parent


def _python(code: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-c", textwrap.dedent(code)], capture_output=True, text=True
    )


def test_no_gpijax_module_imports_cec():
    """gpijax is the core: cec depends on it, never the other way (entry points instead)."""
    offenders = []
    for path in sorted(ROOT.rglob("*.py")):
        tree = ast.parse(path.read_text(), filename=str(path))
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0:
                names = [node.module or ""]
            elif (
                isinstance(node, ast.Call)
                and node.args
                and isinstance(node.args[0], ast.Constant)
                and getattr(node.func, "attr", getattr(node.func, "id", "")) == "import_module"
            ):
                names = [str(node.args[0].value)]
            else:
                continue
            offenders += [
                f"{path.name}:{node.lineno} {n}" for n in names if n.split(".")[0] == "cec"
            ]
    assert not offenders, offenders


def test_cec_is_an_entry_point():
    from importlib.metadata import entry_points

    eps = {ep.name: ep.value for ep in entry_points(group=registry.ENTRY_POINT_GROUP)}
    assert eps.get("cec") == "cec.registry:register"  # pyproject.toml (reinstall to update)
    assert registry.controller_names() == ("simple", "gpi", "cec")


def test_cli_without_cec():
    """With cec unimportable, gpijax and its CLI work; `--controller cec` is a one-line error."""
    r = _python(
        """
        import sys
        sys.modules["cec"] = None  # import cec fails
        import contextlib, io
        import gpijax
        from gpijax import registry
        from gpijax.cli import build_parser, main

        args = build_parser().parse_args(["simulate"])
        assert registry.controller_names() == ("simple", "gpi"), registry.controller_names()
        assert not hasattr(args, "horizon") and args.contact_probability > 0
        assert "cec" in registry.unavailable()
        with contextlib.redirect_stdout(io.StringIO()):
            assert main(["simulate", "--controller", "simple", "--set", "episode.steps=3"]) == 0
        assert "casadi" not in sys.modules
        try:
            main(["simulate", "--controller", "cec"])
        except SystemExit as exc:
            assert exc.code == 2
        else:
            raise AssertionError("no error")
        """
    )
    assert r.returncode == 0, r.stderr
    err = r.stderr.strip().splitlines()
    assert len(err) == 1 and "controller 'cec' is not available" in err[0], r.stderr
    assert err[0].startswith("gpijax: error: argument --controller:")


def test_the_parser_does_not_import_casadi():
    """The CLI loads cec.registry for the CEC's flags, but CasADi only when a CEC is built."""
    r = _python(
        """
        import sys
        from gpijax.cli import build_parser

        build_parser()
        assert "cec.registry" in sys.modules and "casadi" not in sys.modules
        assert "cec.controller" not in sys.modules
        """
    )
    assert r.returncode == 0, r.stderr


@pytest.fixture
def clean_registry(monkeypatch):
    """The registry as it is, restored after the test."""
    registry.load_entry_points()
    monkeypatch.setattr(registry, "_REGISTRY", dict(registry._REGISTRY))
    return registry


def test_register_controller(clean_registry, capsys):
    from gpijax.cli import main
    from gpijax.controllers import SimpleController

    seen = {}

    def factory(scenario, options):
        seen["gain"] = options.toy_gain
        return SimpleController(scenario, k_v=options.toy_gain)

    def add_arguments(p):
        p.add_argument("--toy-gain", type=float, default=0.5, help="toy: the speed gain")

    entry = registry.register_controller("toy", factory, add_arguments)
    assert registry.register_controller("toy", factory, add_arguments) is entry  # idempotent
    assert registry.get_controller("toy") is entry and "toy" in registry.controller_names()
    with pytest.raises(GpijaxError, match="'toy' is already registered"):
        registry.register_controller("toy", lambda s, o: None)
    for bad in ("", "two words", None):
        with pytest.raises(GpijaxError, match="controller name"):
            registry.register_controller(bad, factory)
    with pytest.raises(GpijaxError, match="factory must be callable"):
        registry.register_controller("other", None)

    argv = ["simulate", "--controller", "toy", "--toy-gain", "0.3", "--set", "episode.steps=3"]
    assert main(argv) == 0
    assert seen["gain"] == 0.3 and "controller toy" in capsys.readouterr().out


def test_unknown_controller_is_one_line():
    with pytest.raises(GpijaxError, match=r"unknown controller 'nope' \(choose from simple, gpi"):
        registry.get_controller("nope")


def test_cec_flags_reach_its_settings():
    from cec import CECSettings
    from cec.registry import settings_from_options
    from gpijax.cli import build_parser

    argv = ["simulate", "--controller", "cec", "--horizon", "4", "--solver", "ipopt"]
    argv += ["--terminal", "none", "--margin", "0.1", "--contact-probability", "1e-4"]
    argv += ["--no-safety"]
    got = settings_from_options(build_parser().parse_args(argv))
    want = CECSettings(
        horizon=4, solver="ipopt", terminal="none", margin=0.1, contact_probability=1e-4
    )
    assert got == CECSettings(**{**want.__dict__, "safety": False})
    assert settings_from_options(build_parser().parse_args(["simulate"])) == CECSettings()


def test_demo_builds_the_cec_through_the_registry():
    """The demo's CEC (gpijax.demo) is the CLI's with --horizon 10: CECSettings(horizon=10)."""
    from cec import CECController, CECSettings
    from gpijax.cli import simulate_options
    from gpijax.scenario import Scenario

    ctrl = registry.build_controller(
        "cec", Scenario(), simulate_options(controller="cec", horizon=10)
    )
    assert isinstance(ctrl, CECController) and ctrl.settings == CECSettings(horizon=10)
    with pytest.raises(GpijaxError, match="unknown option.*no_such"):
        simulate_options(no_such=1)
    with pytest.raises(GpijaxError, match="unknown controller"):
        simulate_options(controller="nope")


def test_demo_without_cec_fails_before_any_work(tmp_path):
    out = tmp_path / "out"
    r = _python(
        f"""
        import sys
        sys.modules["cec"] = None
        from gpijax.demo import main
        main(["--out", {str(out)!r}])
        """
    )
    assert r.returncode == 1 and not out.exists()
    assert "controller 'cec' is not available" in r.stderr and "--no-cec" in r.stderr
    assert "Traceback" not in r.stderr and "GPI policy" not in r.stdout
