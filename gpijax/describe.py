"""Human-readable text for the command line: the summary of a policy file (``gpijax info``)."""

from __future__ import annotations

import json
import math
from pathlib import Path

from .policy_file import load_policy

__all__ = ["describe_policy_file"]


def _num(v) -> float:
    """A number from an attribute for display (NaN where it is not one)."""
    if isinstance(v, bool):
        return float(v)
    try:
        return float(v)
    except (TypeError, ValueError):
        return math.nan


def describe_policy_file(path: str | Path) -> str:
    """Human-readable summary of a policy file (``gpijax info``).

    Args:
        path: the policy file.

    Returns:
        The summary, one line per property (no trailing newline).

    Raises:
        PolicyFileError: what :func:`~gpijax.policy_file.load_policy` refuses, edited provenance
            included (the scenario shown is the one that hashes to the file's ``scenario_hash``).
    """
    p = load_policy(path)  # validates the JSON attributes and the scenario's hash too
    g, a = p.grid, p.attrs
    settings = json.loads(a.get("settings_json", "{}"))
    hist = [h for h in json.loads(a.get("history_json", "[]")) if isinstance(h, dict)]
    lines = [
        f"{path}",
        f"  format        {a.get('format')} v{a.get('format_version')}, gpijax {a.get('package_version')}",
        f"  grid          {g.nx}x{g.ny}x{g.nth} over e_x, e_y in [-{g.extent:g}, {g.extent:g}] m, T = {g.period}"
        f" ({g.n_states:,} states)",
        f"  controls      {len(p.controls)} (v in [{p.controls[:, 0].min():g}, {p.controls[:, 0].max():g}],"
        f" w in [{p.controls[:, 1].min():g}, {p.controls[:, 1].max():g}])",
        f"  transition    {a.get('transition')}",
        f"  settings      {json.dumps(settings)}",
        f"  converged     {bool(a.get('converged'))} after {len(hist)} improvements, "
        f"{sum(_num(h.get('eval_sweeps')) for h in hist):g} evaluation sweeps",
    ]
    if hist:
        lines.append(
            f"  residual      {_num(hist[-1].get('residual')):.4g} "
            f"(relative {_num(hist[-1].get('relative_residual')):.2e})"
        )
    timings = json.loads(a.get("timings_json", "{}"))
    if timings:
        lines.append(f"  solve time    {_num(timings.get('total')):.1f} s")
    lines.append(
        f"  clamped       {100 * _num(a.get('clamped_fraction')):.2f}% of pairs at the grid edge"
    )
    lines.append(f"  value         min {p.value.min():.4g}, max {p.value.max():.4g}")
    sc = p.scenario
    lines.append(
        f"  scenario      {sc.reference.kind} reference, cost preset {sc.cost.preset!r}, gamma {sc.cost.gamma}"
    )
    lines.append(f"  content hash  {a.get('content_hash')}")
    return "\n".join(lines)
