"""The stress-seed tool's command line: one-line usage errors, and one short CEC run."""

import json

import pytest

from benchmarks.stress_seeds import main


@pytest.mark.parametrize(
    "argv, fragment",
    [
        (["default", "cec", "10", "10"], "LAST (10) must be above FIRST (10)"),
        (["default", "cec", "--set", "pose_weight"], "expected KEY=VALUE"),
        (["default", "cec", "--set", "pose_weight=ten"], "must be a Python literal"),
        (["default", "cec", "--set", "no_such=1"], "no_such is not a cec setting"),
        (["default", "gpi", "--set", "pose_weight=1.0"], "pose_weight is not a gpi setting"),
        (["default", "gpi", "--solve", "turning_cost"], "expected KEY=VALUE"),
        (["default", "gpi", "--solve", "no_such=1"], "no_such is not a SolverSettings field"),
        (["default", "gpi", "--solve", "turning_cost=-1.0"], "--solve: turning_cost must be"),
        (["default", "cec", "--solve", "turning_cost=1.0"], "only the gpi controller is solved"),
    ],
)
def test_usage_errors_are_one_line(argv, fragment, capsys):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert fragment in err and "Traceback" not in err


def test_two_cec_seeds_report_and_progress(tmp_path, capsys):
    out = tmp_path / "s.jsonl"
    assert main(["default", "cec", "100", "102", "--out", str(out)]) == 0
    cap = capsys.readouterr()
    rec = json.loads(cap.out.strip())
    assert rec == json.loads(out.read_text().strip())
    assert rec["seeds"] == [100, 101] and rec["controller"] == "cec"
    assert rec["collision_steps"] == 0 and rec["contact_seeds"] == []
    assert rec["q001_clearance"] >= rec["min_clearance"] > 0.0
    assert "stress default cec: 2/2 seeds, 0 with contact" in cap.err
