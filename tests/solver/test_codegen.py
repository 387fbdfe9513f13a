"""The generated cotangent kernels (solver/energy/_cotangent_numba.py) are exactly what their
generator (solver/codegen/gen_cotangent.py) writes with the pinned sympy: regenerated in memory
and compared byte for byte, so the committed file cannot drift from its source."""

import re
from pathlib import Path

import pytest

from shellinfer.solver.codegen import gen_cotangent

ROOT = Path(__file__).resolve().parents[2]


def test_pinned_sympy_is_the_generators():
    pyproject = (ROOT / "pyproject.toml").read_text()
    test_extra = re.search(r"^test = \[(.*)\]$", pyproject, re.M).group(1)
    assert f'"sympy=={gen_cotangent.SYMPY_VERSION}"' in test_extra


def test_committed_kernels_are_the_generators_output():
    assert gen_cotangent.render() == gen_cotangent.TARGET.read_text()


def test_other_sympy_versions_are_refused(monkeypatch, capsys):
    import sympy

    monkeypatch.setattr(sympy, "__version__", "0.0.1")
    assert gen_cotangent.main(["--check"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("shellinfer: ") and gen_cotangent.SYMPY_VERSION in err[0]


def test_check_needs_a_mode():
    with pytest.raises(SystemExit):
        gen_cotangent.main([])
