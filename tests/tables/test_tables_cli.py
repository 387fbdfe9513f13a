import json

from shellinfer.cli import main


def test_build_dry_run_lists_meshes(tmp_path, capsys):
    assert main(["tables", "build", "--dry-run", "--store", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "150 runs in the grid (12 fvk x 5 nu" in out and "40962" in out and "edge/sqrt(dR)" in out


def test_build_laws_info_with_injected_runner(tmp_path, capsys):
    args = ["tables", "build", "--store", str(tmp_path / "s"), "--out", str(tmp_path / "t"), "--fvk", "1e3", "1e4",
            "--poisson", "0", "0.5", "--vertices", "642", "--workers", "1", "--run-fn", "tables_double:fake_run"]
    assert main(args) == 1  # refuses to assemble test-double runs into a table
    assert "real solver output" in capsys.readouterr().err
    assert main(args + ["--allow-test-double"]) == 0
    assert "0 computed, 8 already done" in capsys.readouterr().out
    assert main(["tables", "laws", "--table", str(tmp_path / "t"), "--out", str(tmp_path / "laws"),
                 "--allow-test-double"]) == 0
    laws = json.loads((tmp_path / "laws" / "laws.json").read_text())
    assert laws["coverage"]["runs"] == 8
    assert main(["tables", "info", "--table", str(tmp_path / "t"), "--allow-test-double",
                 "--store", str(tmp_path / "s")]) == 0
    out = capsys.readouterr().out
    assert "test-double-1" in out and "8 verified run(s)" in out


def test_info_without_table_is_one_clear_line(tmp_path, capsys):
    assert main(["tables", "info", "--table", str(tmp_path)]) == 1
    err = capsys.readouterr().err
    assert err.startswith("shellinfer: no table manifest") and err.count("\n") == 1


def test_list_options_take_several_values():
    """--fvk 800 1500 the usual way; the quoted form of older scripts gives the same grid."""
    from shellinfer.cli import build_parser

    parser = build_parser()
    usual = parser.parse_args(["tables", "build", "--fvk", "800", "1500", "--poisson", "-0.8", "0.5"])
    quoted = parser.parse_args(["tables", "build", "--fvk", "800 1500", "--poisson", "-0.8 0.5"])
    assert usual.fvk == quoted.fvk == (800.0, 1500.0)
    assert usual.poisson == quoted.poisson == (-0.8, 0.5)
    assert parser.parse_args(["tables", "build"]).poisson == (-0.8, -0.5, 0.0, 0.3, 0.5)
