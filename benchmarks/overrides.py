"""``--set NAME=VALUE`` settings overrides shared by the solver benchmarks (bench_solver.py,
step_rule.py, trace_equilibrium.py): ``NAME`` a DeflationSettings field, ``newton.NAME`` a
NewtonSettings one."""

from __future__ import annotations

NEWTON_PREFIX = "newton."


def parse_value(text: str):
    """An override's value: true/false, an int, a float, or a comma-separated tuple of those."""
    if "," in text:
        return tuple(parse_value(t) for t in text.split(",") if t)
    if text.lower() in ("true", "false"):
        return text.lower() == "true"
    return int(text) if text.lstrip("-").isdigit() else float(text)


def split_overrides(pairs) -> tuple[dict, dict]:
    """NAME=VALUE pairs as (DeflationSettings, NewtonSettings) field overrides."""
    deflation, newton = {}, {}
    for pair in pairs:
        if "=" not in pair:
            raise SystemExit(f"shellinfer: --set takes NAME=VALUE, not {pair!r}")
        name, text = pair.split("=", 1)
        if name.startswith(NEWTON_PREFIX):
            newton[name[len(NEWTON_PREFIX):]] = parse_value(text)
        else:
            deflation[name] = parse_value(text)
    return deflation, newton
