"""Reading images: formats, bit depths, pages, and every kind of bad input -> MeasurementError / CLI rows."""

import csv

import cv2
import numpy as np
import pytest

from shellinfer.cli import main
from shellinfer.errors import MeasurementError
from shellinfer.image import measure_image, read_pages
from shellinfer.image.synthetic import Camera, CapsuleShape, render_field


@pytest.fixture(scope="module")
def capsule16():
    rng = np.random.default_rng(7)
    shp = CapsuleShape(0.8, folds=7, amplitude=0.08, corner_sharpness=2.0, fold_depth=0.03)
    img, truth = render_field([(shp, (150.0, 140.0), 100.0)], (300, 320), shading="brightfield",
                              camera=Camera(bits=16, blur_px=1.0), rng=rng)
    return img, truth[0]


def test_tiff_16_and_8_bit_agree(tmp_path, capsule16):
    img16, truth = capsule16
    p16, p8 = tmp_path / "a16.tif", tmp_path / "a8.tif"
    cv2.imwrite(str(p16), img16)
    cv2.imwrite(str(p8), (img16 // 257).astype(np.uint8))
    assert read_pages(p16)[0].max() > 255  # 16-bit range kept
    m16, m8 = measure_image(p16)[0], measure_image(p8)[0]
    for m in (m16, m8):
        assert m.status == "ok" and m.state == "polygonal" and abs(m.folds - 7) <= 1
        assert abs(m.capsule_radius_px - truth.radius_px) < 0.03 * truth.radius_px
    assert abs(m16.capsule_radius_px - m8.capsule_radius_px) < 0.5


def test_multipage_tiff_measured_page_by_page(tmp_path, capsule16):
    img16, _ = capsule16
    blank = np.full_like(img16, int(np.median(img16)))
    p = tmp_path / "stack.tif"
    assert cv2.imwritemulti(str(p), [img16, np.ascontiguousarray(img16[:, ::-1])])
    ms = measure_image(p)
    assert sorted(m.page for m in ms) == [0, 1]
    assert all(m.state == "polygonal" for m in ms)
    p2 = tmp_path / "stack_blank.tif"
    cv2.imwritemulti(str(p2), [img16, blank])
    with pytest.raises(MeasurementError, match="page 2.*no capsule"):
        measure_image(p2)


def test_jpeg_and_colour_png(tmp_path, capsule16):
    img16, truth = capsule16
    g8 = (img16 // 257).astype(np.uint8)
    pj = tmp_path / "a.jpg"
    cv2.imwrite(str(pj), g8, [cv2.IMWRITE_JPEG_QUALITY, 85])
    pc = tmp_path / "a.png"
    cv2.imwrite(str(pc), np.dstack([g8 // 2, g8, g8]))
    for p in (pj, pc):
        m = measure_image(p)[0]
        assert m.state == "polygonal" and abs(m.folds - 7) <= 1
        assert abs(m.rim_radius_px - truth.rim_radius_px) < 0.04 * truth.rim_radius_px


@pytest.mark.parametrize("kind", ["missing", "text", "truncated_png", "truncated_jpeg", "truncated_tiff", "blank", "empty"])
def test_bad_inputs_raise_clear_errors(tmp_path, capsule16, kind):
    img16, _ = capsule16
    g8 = (img16 // 257).astype(np.uint8)
    p = tmp_path / f"{kind}.img"
    expect = {"missing": "no such file", "text": "not a PNG, TIFF or JPEG", "truncated_png": "truncated PNG",
              "truncated_jpeg": "truncated JPEG", "truncated_tiff": "truncated TIFF", "blank": "no capsule",
              "empty": "empty file"}[kind]
    if kind == "text":
        p.write_text("hello, not an image\n")
    elif kind.startswith("truncated"):
        ext = {"png": ".png", "jpeg": ".jpg", "tiff": ".tif"}[kind.split("_")[1]]
        ok, buf = cv2.imencode(ext, g8)
        data = buf.tobytes()
        p.write_bytes(data[: len(data) * 2 // 3])
    elif kind == "blank":
        rng = np.random.default_rng(1)
        cv2.imwrite(str(p.with_suffix(".png")), (100 + rng.normal(0, 3, (200, 220))).astype(np.uint8))
        p = p.with_suffix(".png")
    elif kind == "empty":
        p.write_bytes(b"")
    with pytest.raises(MeasurementError) as ei:
        measure_image(p)
    assert str(p) in str(ei.value) and expect in str(ei.value)


def test_cli_batch_continues_past_bad_files(tmp_path, capsule16, capsys):
    img16, _ = capsule16
    good = tmp_path / "good.tif"
    cv2.imwrite(str(good), img16)
    bad = tmp_path / "bad.png"
    bad.write_text("nope")
    out = tmp_path / "res.csv"
    ov = tmp_path / "ov"
    rc = main(["measure", str(bad), str(good), str(tmp_path / "missing.png"), "--pixel-size-um", "0.5",
               "--overlays", str(ov), "--out", str(out)])
    assert rc == 2  # unreadable inputs: bad input, although the good file was measured and written
    captured = capsys.readouterr()
    err = captured.err.strip().splitlines()
    assert len(err) == 2 and all(line.startswith("shellinfer: ") for line in err)
    assert "bad.png" in err[0] and "missing.png" in err[1]
    out_lines = captured.out.strip().splitlines()
    assert out_lines[0].startswith("good.tif: 1 capsule: ")
    assert out_lines[-1].startswith("measured 3 images: 1 capsule (") and "2 images failed" in out_lines[-1]
    rows = list(csv.DictReader(out.open()))
    assert [r["status"] for r in rows] == ["error", "ok", "error"]
    for col in ("file", "status", "error", "capsule_x_px", "capsule_y_px", "capsule_radius_px", "rim_radius_px",
                "dv_over_v", "dv_over_v_sd", "folds", "folds_sd", "state", "capsule_radius_um", "rim_radius_um"):
        assert col in rows[0]
    assert abs(float(rows[1]["capsule_radius_um"]) - 0.5 * float(rows[1]["capsule_radius_px"])) < 1e-6
    assert (ov / "good_overlay.png").exists()
    assert cv2.imread(str(ov / "good_overlay.png")).shape[:2] == img16.shape


def test_cli_all_good_exits_zero(tmp_path, capsule16):
    img16, _ = capsule16
    good = tmp_path / "good.png"
    cv2.imwrite(str(good), img16)
    assert main(["measure", str(good), "--out", str(tmp_path / "r.csv")]) == 0


def test_cli_readable_image_without_capsule_exits_one(tmp_path, capsys):
    """No capsule on a readable image is a failed measurement (exit 1), not bad input (exit 2)."""
    flat = tmp_path / "flat.png"
    cv2.imwrite(str(flat), np.full((64, 64), 128, np.uint8))
    assert main(["measure", str(flat), "--out", str(tmp_path / "r.csv")]) == 1
    assert "no capsule found" in capsys.readouterr().err
