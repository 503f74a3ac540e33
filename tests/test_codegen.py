"""The CEC's compiled NLP (cec.codegen): same optimum as the interpreted one, cached, and a
clean fallback without a compiler."""

import logging
import shutil
from dataclasses import replace

import numpy as np
import pytest

from cec import CECController, CECSettings
from cec.codegen import codegen_enabled
from gpijax import Scenario

needs_cc = pytest.mark.skipif(shutil.which("cc") is None, reason="no C compiler")


def _solve(settings):
    s = Scenario()
    ctrl = CECController(s, settings)
    x, stats = ctrl.solve(0, np.array(s.episode.start))
    assert stats["success"]
    return ctrl, x, float(stats["sol"]["f"])


@needs_cc
def test_compiled_nlp_gives_the_interpreted_optimum_and_is_cached(tmp_path, monkeypatch):
    monkeypatch.setenv("GPIJAX_CACHE", str(tmp_path))
    st = CECSettings(horizon=4, solver="fatrop")
    plain, x_plain, f_plain = _solve(replace(st, codegen=False))
    comp, x_comp, f_comp = _solve(replace(st, codegen=True))
    assert comp.layout.compiled and not plain.layout.compiled
    assert f_comp == pytest.approx(f_plain, rel=1e-12)
    np.testing.assert_allclose(x_comp, x_plain, rtol=0, atol=1e-10)
    libs = list((tmp_path / "cec").glob("nlp-*.so"))
    assert len(libs) == 1
    stamp = libs[0].stat().st_mtime_ns
    again, _, _ = _solve(replace(st, codegen=True))
    assert again.layout.compiled
    assert list((tmp_path / "cec").glob("nlp-*.so")) == libs  # reused, not rebuilt
    assert libs[0].stat().st_mtime_ns == stamp
    assert not list((tmp_path / "cec").glob(".*tmp*"))  # no temporaries left behind


def test_without_a_compiler_the_nlp_runs_interpreted(tmp_path, monkeypatch, caplog):
    monkeypatch.setenv("GPIJAX_CACHE", str(tmp_path))
    monkeypatch.setenv("CC", str(tmp_path / "no-such-cc"))
    with caplog.at_level(logging.WARNING, logger="cec.codegen"):
        ctrl, _, f = _solve(CECSettings(horizon=4, codegen=True))
    assert not ctrl.layout.compiled
    assert any("no C compiler" in r.getMessage() for r in caplog.records)
    assert not (tmp_path / "cec").exists()


@needs_cc
def test_a_failing_compile_falls_back(tmp_path, monkeypatch, caplog):
    fake = tmp_path / "cc"
    fake.write_text("#!/bin/sh\necho 'cc: fatal error: broken' >&2\nexit 1\n")
    fake.chmod(0o755)
    monkeypatch.setenv("GPIJAX_CACHE", str(tmp_path / "cache"))
    monkeypatch.setenv("CC", str(fake))
    with caplog.at_level(logging.WARNING, logger="cec.codegen"):
        ctrl, _, _ = _solve(CECSettings(horizon=4, codegen=True))
    assert not ctrl.layout.compiled
    assert any("broken" in r.getMessage() for r in caplog.records)
    assert not list((tmp_path / "cache" / "cec").glob("*"))  # no half-written library


def test_codegen_switch(monkeypatch):
    monkeypatch.setenv("GPIJAX_CEC_CODEGEN", "0")
    assert not codegen_enabled(None) and codegen_enabled(True)
    monkeypatch.setenv("GPIJAX_CEC_CODEGEN", "1")
    assert codegen_enabled(None) and not codegen_enabled(False)
