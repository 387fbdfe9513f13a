"""Every example under examples/ runs and gives its documented (golden) numbers."""

import importlib.util
import os

import numpy as np

EXAMPLES = os.path.join(os.path.dirname(__file__), "..", "..", "examples")


def load(name):
    spec = importlib.util.spec_from_file_location(name, os.path.join(EXAMPLES, f"{name}.py"))
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    assert mod.__doc__ and "What it shows" in mod.__doc__
    return mod


def test_thickness_from_folds():
    post = load("thickness_from_folds").main()
    doc = post.to_json_dict()["parameters"]
    # d/R ~ (0.94/9)^2 = 0.0109; d = (d/R) R with R = 40 um
    assert 0.0100 < doc["d_over_r"]["median"] < 0.0125
    assert 0.40 < doc["thickness_um"]["median"] < 0.50
    assert doc["young_pa"]["identified"] is False and doc["poisson"]["identified"] is False


def test_compare_nu_priors():
    rows = load("compare_nu_priors").main()
    assert len(rows) == 4
    assert all(r["nu KL nats"] < 0.1 for r in rows)  # nu barely identified in either case
    poly = [r for r in rows if r["observation"].startswith("polygonal")]
    assert abs(np.log(poly[0]["d/R median"] / poly[1]["d/R median"])) < 0.05  # the prior hardly matters
    axi = [r for r in rows if r["observation"].startswith("axisymmetric")]
    assert axi[0]["d/R q05"] < axi[1]["d/R q05"]  # auxetic nu allows thinner axisymmetric shells


def test_make_sample_micrograph(tmp_path):
    mod = load("make_sample_micrograph")
    path, truth = mod.render(str(tmp_path / "cap.png"))
    assert os.path.getsize(path) < 300_000
    assert truth.folds == 9 and truth.state == "polygonal"
    assert 0.25 < mod.dv_over_v(mod.RIM_ANGLE) < 0.30  # rim at 0.84 R, inside the measurable band
    bundled = os.path.join(EXAMPLES, "data", "capsule_polygonal.png")
    assert os.path.exists(bundled) and os.path.getsize(bundled) < 300_000


def test_analyse_micrograph(tmp_path):
    doc = load("analyse_micrograph").main(str(tmp_path / "out"), extra_args=("--walkers", "16", "--max-steps", "2000"))
    m = doc["measurement"]
    assert m["state"] == "polygonal" and abs(m["folds"] - 9) <= 1
    assert doc["parameters"]["thickness_um"]["identified"]


def test_batch_thickness():
    from shellinfer.inference import SamplerSettings

    batch = load("batch_thickness").main(SamplerSettings(nwalkers=16, max_steps=1500, min_steps=1000))
    d = batch.parameter_json("thickness_um")
    assert 0.25 < d["median"] < 0.5 and batch.consistent
    own = batch.capsule_table()
    assert (d["q95"] - d["q05"]) < (own["d_q95_um"] - own["d_q05_um"]).min()  # together narrower than any one
