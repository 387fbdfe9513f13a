"""``--set NAME=VALUE`` settings overrides shared by the solver benchmarks (bench_solver.py,
step_rule.py: ``NAME`` a DeflationSettings field, ``newton.NAME`` a NewtonSettings one;
trace_equilibrium.py: ``NAME`` a NewtonSettings field)."""

from __future__ import annotations

NEWTON_PREFIX = "newton."


def parse_value(text: str):
    """An override's value: true/false, an int, a float, or a comma-separated tuple of those."""
    if "," in text:
        return tuple(parse_value(t) for t in text.split(",") if t)
    if text.lower() in ("true", "false"):
        return text.lower() == "true"
    return int(text) if text.lstrip("-").isdigit() else float(text)


def parse_pairs(pairs) -> dict:
    """NAME=VALUE pairs as {NAME: value}; a pair without '=' ends the run with one line."""
    out = {}
    for pair in pairs:
        if "=" not in pair:
            raise SystemExit(f"shellinfer: --set takes NAME=VALUE, not {pair!r}")
        name, text = pair.split("=", 1)
        out[name] = parse_value(text)
    return out


def split_overrides(pairs) -> tuple[dict, dict]:
    """NAME=VALUE pairs as (DeflationSettings, NewtonSettings) field overrides."""
    values = parse_pairs(pairs)
    newton = {k[len(NEWTON_PREFIX):]: v for k, v in values.items() if k.startswith(NEWTON_PREFIX)}
    return {k: v for k, v in values.items() if not k.startswith(NEWTON_PREFIX)}, newton
