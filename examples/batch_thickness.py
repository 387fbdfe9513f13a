"""One wall thickness from several capsules of one synthesis (joint inference of a batch).

What it shows: capsules made together share the wall thickness d and the material, while each has
its own radius R and volume change DeltaV/V. Here four capsules of R = 12 to 45 um, deeply
deflated, show W = 5 to 11 s-cones (the fold law W = 0.940 (d/R)^-1/2 with d ~ 0.4 um gives more folds
on larger capsules). Each capsule alone gives d to within a factor ~2 (90 %); together they narrow
it, and the consistency check says whether one d explains them all. `shellinfer analyse FOLDER`
does the same from micrographs (docs/batch.md).

Run:  python examples/batch_thickness.py
"""

from shellinfer.forward import LawsForward
from shellinfer.inference import Observation, SamplerSettings, infer_batch

CAPSULES = {  # label: (W, DeltaV/V, R in um)
    "small": (5, 0.60, 12.0),
    "medium": (7, 0.58, 22.0),
    "large": (9, 0.63, 33.0),
    "largest": (11, 0.62, 45.0),
}


def main(settings=SamplerSettings(nwalkers=32, max_steps=4000)):
    observations = [Observation(folds=w, dv_over_v=dv, dv_over_v_sd=0.03, radius_um=r, radius_sd_um=0.5)
                    for w, dv, r in CAPSULES.values()]
    batch = infer_batch(observations, LawsForward(), seed=1, labels=list(CAPSULES),
                        settings=settings)
    print(batch.capsule_table()[["label", "folds", "radius_um", "d_q05_um", "d_median_um", "d_q95_um", "outlier"]]
          .to_string(index=False, float_format="%.3g"))
    d = batch.parameter_json("thickness_um")
    print(f"\njoint d = {d['median']:.3g} um (90 %: {d['q05']:.3g} .. {d['q95']:.3g})")
    print(f"consistency: {batch.verdict}")
    return batch


if __name__ == "__main__":
    main()
