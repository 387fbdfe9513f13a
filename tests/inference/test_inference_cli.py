"""`shellinfer infer` and `shellinfer analyse` end to end: files, report content, bad input -> exit 2."""

import dataclasses
import json
import os

import numpy as np
import pytest

from shellinfer.cli import main

FAST = ["--walkers", "16", "--max-steps", "1500"]


def test_infer_writes_summary_report_chain(tmp_path, capsys):
    out = tmp_path / "run"
    rc = main(["infer", "--folds", "9", "--folds-sd", "0.5", "--dv-over-v", "0.6", "--dv-sd", "0.03",
               "--radius-um", "40", "--radius-sd-um", "2", "--seed", "3", "--out", str(out)] + FAST)
    assert rc == 0
    doc = json.loads((out / "summary.json").read_text())
    assert set(doc["parameters"]) == {"d_over_r", "poisson", "young_pa", "thickness_um"}
    for name in ("d_over_r", "thickness_um"):
        assert set(doc["parameters"][name]) >= {"median", "q05", "q16", "q84", "q95", "identified"}
    assert doc["parameters"]["young_pa"] == {"identified": False, "reason": doc["parameters"]["young_pa"]["reason"]}
    assert doc["seed"] == 3 and doc["forward_model"]["name"] == "resolved"  # the default
    html = (out / "report.html").read_text()
    assert html.count("data:image/png;base64,") >= 4
    assert "Eur. Phys. J. E 35, 48 (2012)" in html and "Numerical deflation of beach balls" in html
    import re

    assert not re.search(r"(src|href)=['\"]?(https?:|file:|/)", html) and "<link" not in html  # self-contained
    with np.load(out / "chain.npz") as z:
        assert z["chain"].shape[1:] == (16, 3)
    assert "thickness_um" in capsys.readouterr().out
    # re-plot / resume from the saved chain
    rc = main(["infer", "--folds", "9", "--folds-sd", "0.5", "--dv-over-v", "0.6", "--dv-sd", "0.03",
               "--radius-um", "40", "--radius-sd-um", "2", "--seed", "3", "--resume", str(out / "chain.npz"),
               "--no-report", "--out", str(tmp_path / "again")] + FAST)
    assert rc == 0


def test_resolved_forward_leaves_the_thickness_to_the_other_observables(tmp_path):
    """The same capsule (W 9 at dV/V 0.6, no pressure) through 'laws' and 'resolved': the law pins d/R
    near 0.94^2 / 81 = 0.011; with the refined-mesh W (the same at every d/R) only the polygonal state
    bounds it (second buckling below dV/V 0.6), so its 90 % interval is several times wider, and the
    report says why."""
    def interval(forward):
        out = tmp_path / forward
        rc = main(["infer", "--folds", "9", "--folds-sd", "0.5", "--dv-over-v", "0.6", "--dv-sd", "0.03",
                   "--seed", "3", "--forward", forward, "--out", str(out)] + FAST)
        assert rc == 0
        doc = json.loads((out / "summary.json").read_text())
        assert doc["forward_model"]["name"] == forward
        q = doc["parameters"]["d_over_r"]
        return q["q95"] / q["q05"], q["median"], (out / "report.html").read_text()

    laws_ratio, laws_median, _ = interval("laws")
    ratio, _, html = interval("resolved")
    assert laws_median == pytest.approx(0.94**2 / 81, rel=0.3)
    assert ratio > 2 * laws_ratio  # measured 3.3x
    assert "carries no thickness information" in html and "forward model 'resolved'" in html
    assert "the same at every thickness, so the replicated counts centre on the model's W" in html
    # A chain of one forward model is not continued with another.
    rc = main(["infer", "--folds", "9", "--folds-sd", "0.5", "--dv-over-v", "0.6", "--dv-sd", "0.03", "--seed", "3",
               "--forward", "resolved", "--resume", str(tmp_path / "laws" / "chain.npz"), "--no-report",
               "--out", str(tmp_path / "mixed")] + FAST)
    assert rc == 2


@pytest.mark.parametrize(
    "argv",
    [
        ["--folds", "-2"],
        ["--folds", "2"],
        ["--folds", "7.5"],
        ["--folds", "8", "--folds-sd", "0"],
        ["--folds", "8", "--dv-over-v", "0.5", "--dv-sd", "-0.1"],
        ["--folds", "8", "--poisson-range", "-1.2", "0.5"],
        ["--folds", "8", "--poisson-range", "0", "0.7"],
        ["--folds", "8", "--pressure-pa", "100"],
        ["--state", "spherical", "--folds", "6"],
    ],
)
def test_bad_input_one_line_exit_2(argv, tmp_path, capsys):
    rc = main(["infer", *argv, "--out", str(tmp_path / "x")])
    err = capsys.readouterr().err
    assert rc == 2
    assert err.startswith("shellinfer: ") and err.count("\n") == 1


def test_tables_forward_fails_clearly_when_absent(tmp_path, capsys):
    """--forward tables with a folder holding no table: one line, exit 1 (the input is not usable)."""
    empty = tmp_path / "no_table"
    empty.mkdir()
    rc = main(["infer", "--folds", "8", "--forward", "tables", "--table", str(empty), "--out", str(tmp_path / "t")])
    err = capsys.readouterr().err
    assert rc == 1 and err.startswith("shellinfer: ") and "table" in err and err.count("\n") == 1


# ---- analyse ---------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class _Measured:
    """A stand-in with the CapsuleMeasurement interface (issue 3), to test analyse's own logic."""

    folds: int = 9
    folds_sd: float = 0.5
    dv_over_v: float = 0.6
    dv_over_v_sd: float = 0.04
    state: str = "polygonal"
    capsule_radius_px: float = 80.0
    capsule_radius_sd_px: float = 0.5
    status: str = "ok"
    error: str = ""

    def to_row(self, pixel_size_um):
        row = dataclasses.asdict(self)
        row["capsule_radius_um"] = self.capsule_radius_px * pixel_size_um
        row["capsule_radius_sd_um"] = self.capsule_radius_sd_px * pixel_size_um
        return row


def _png(path):
    import cv2

    img = np.zeros((64, 64), np.uint8)
    cv2.circle(img, (32, 32), 20, 200, -1)
    cv2.imwrite(str(path), img)
    return path


def test_analyse_with_a_measurement_double(tmp_path, monkeypatch):
    import shellinfer.image as image_pkg

    def write_overlay(image_path, measurements, out_png, **kw):
        _png(out_png)

    monkeypatch.setattr(image_pkg, "measure_image", lambda path, pixel_size_um=None: [_Measured()], raising=False)
    monkeypatch.setattr(image_pkg, "write_overlay", write_overlay, raising=False)
    img = _png(tmp_path / "cap.png")
    out = tmp_path / "an"
    rc = main(["analyse", str(img), "--pixel-size-um", "0.5", "--out", str(out)] + FAST)
    assert rc == 0
    doc = json.loads((out / "summary.json").read_text())
    assert doc["measurement"]["folds"] == 9 and doc["measurement"]["capsule_radius_um"] == 40.0
    assert doc["observation"]["radius_um"] == 40.0 and doc["observation"]["folds_sd"] == 0.5
    t = doc["parameters"]["thickness_um"]
    assert t["identified"] and t["median"] == pytest.approx(40 * doc["parameters"]["d_over_r"]["median"], rel=0.1)
    assert "measurement overlay" in (out / "report.html").read_text()
    # a command-line value overrides the measured one
    rc = main(["analyse", str(img), "--pixel-size-um", "0.5", "--folds", "12", "--no-report", "--out", str(out)] + FAST)
    assert rc == 0 and json.loads((out / "summary.json").read_text())["observation"]["folds"] == 12


def test_analyse_unreadable_image_exit_2(tmp_path, capsys):
    bad = tmp_path / "bad.png"
    bad.write_bytes(b"not an image at all")
    rc = main(["analyse", str(bad), "--pixel-size-um", "0.5", "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert rc == 2 and err.startswith("shellinfer: ") and err.count("\n") == 1
    rc = main(["analyse", str(tmp_path / "missing.png"), "--pixel-size-um", "0.5", "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert rc == 2 and err.startswith("shellinfer: ") and "no such file" in err


def test_analyse_real_image_module(tmp_path):
    sample = os.path.join(os.path.dirname(__file__), "..", "..", "examples", "data", "capsule_polygonal.png")
    out = tmp_path / "real"
    rc = main(["analyse", sample, "--pixel-size-um", "0.5", "--out", str(out)] + FAST)
    assert rc == 0
    doc = json.loads((out / "summary.json").read_text())
    assert "measurement" in doc and doc["parameters"]["d_over_r"]["identified"]


def test_analyse_batch_folder_isolates_bad_files_and_inverts_jointly(tmp_path, monkeypatch, capsys):
    """A folder of micrographs: one folder per capsule, capsules.csv with every input, an unreadable
    file marked there (exit 2), and the joint inference of the capsules that were inverted."""
    import csv

    import shellinfer.image as image_pkg
    from shellinfer.errors import UnreadableImageError

    radii = {"small.png": 40.0, "large.png": 120.0}  # px at 0.5 um/px: R = 20 and 60 um

    def measure_image(path, pixel_size_um=None):
        name = os.path.basename(path)
        if name not in radii:
            raise UnreadableImageError(f"{path}: not a PNG, TIFF or JPEG image")
        folds = 7 if name == "small.png" else 12  # W = 0.94 (d/R)^-1/2 with d = 0.4 um: more folds on the larger one
        return [dataclasses.replace(_Measured(), folds=folds, capsule_radius_px=radii[name])]

    monkeypatch.setattr(image_pkg, "measure_image", measure_image, raising=False)
    monkeypatch.setattr(image_pkg, "write_overlay", lambda image, ms, out_png, **kw: _png(out_png), raising=False)
    folder = tmp_path / "imgs"
    folder.mkdir()
    for name in radii:
        _png(folder / name)
    (folder / "broken.png").write_bytes(b"junk")
    (folder / "notes.txt").write_text("not an image: not taken")
    out = tmp_path / "batch"
    rc = main(["analyse", str(folder), "--pixel-size-um", "0.5", "--out", str(out)] + FAST)
    captured = capsys.readouterr()
    assert rc == 2 and "broken.png" in captured.err
    rows = list(csv.DictReader((out / "capsules.csv").open()))
    assert [(r["file"], r["status"]) for r in rows] == [("broken.png", "error"), ("large.png", "ok"), ("small.png", "ok")]
    for name in ("large", "small"):
        assert (out / name / "summary.json").exists() and (out / name / "report.html").exists()
    doc = json.loads((out / "batch" / "summary.json").read_text())
    assert doc["n_capsules"] == 2 and doc["parameters"]["thickness_um"]["identified"]
    own = [float(r["thickness_um_q95"]) - float(r["thickness_um_q05"]) for r in rows[1:]]
    joint = doc["parameters"]["thickness_um"]["q95"] - doc["parameters"]["thickness_um"]["q05"]
    assert joint < min(own)  # two capsules pin d down better than either alone
    html = (out / "batch" / "report.html").read_text()
    assert html.index("id='results'") < html.index("<h2>Capsules</h2>") and "broken.png" in html
    assert "joint d = " in captured.out


def test_analyse_image_with_two_capsules_gives_one_folder_each(tmp_path, monkeypatch):
    import shellinfer.image as image_pkg

    two = [_Measured(), dataclasses.replace(_Measured(), folds=10, capsule_radius_px=60.0)]
    monkeypatch.setattr(image_pkg, "measure_image", lambda path, pixel_size_um=None: two, raising=False)
    monkeypatch.setattr(image_pkg, "write_overlay", lambda image, ms, out_png, **kw: _png(out_png), raising=False)
    img = _png(tmp_path / "pair.png")
    out = tmp_path / "pair"
    rc = main(["analyse", str(img), "--pixel-size-um", "0.5", "--no-joint", "--no-report", "--out", str(out)] + FAST)
    assert rc == 0
    assert (out / "pair_c0" / "summary.json").exists() and (out / "pair_c1" / "summary.json").exists()
    assert not (out / "batch").exists()
    # --capsule K still picks one capsule of one image, written into DIR itself
    rc = main(["analyse", str(img), "--pixel-size-um", "0.5", "--capsule", "1", "--no-report", "--out", str(tmp_path / "one")] + FAST)
    assert rc == 0 and json.loads((tmp_path / "one" / "summary.json").read_text())["observation"]["folds"] == 10
