"""Compare two priors on the Poisson ratio nu, for two kinds of observation.

What it shows: how much the data say about nu, and how much the choice of nu prior matters.
(1) A polygonal capsule with W = 9 at DeltaV/V = 0.6: the fold law does not depend on nu, so nu
    stays at its prior (KL ~ 0) and d/R hardly changes between the priors.
(2) A capsule still axisymmetric (no folds) at DeltaV/V = 0.35: the second-buckling threshold
    571 ((d/R)/sqrt(1 - nu^2))^2.17 depends on nu, so the lower bound on d/R shifts with the prior:
    a wide prior [-0.9, 0.5] (auxetic materials allowed) against a common-materials prior [0, 0.5].
Both priors are uniform; d/R is log-uniform over the forward model's range.

Run:  python examples/compare_nu_priors.py
"""

import numpy as np

from shellinfer.forward import LawsForward
from shellinfer.inference import Observation, Priors, Problem, infer

PRIORS = {"wide [-0.9, 0.5]": (-0.9, 0.5), "common [0, 0.5]": (0.0, 0.5)}
OBSERVATIONS = {
    "polygonal, W = 9, dV/V = 0.60": Observation(folds=9, dv_over_v=0.60, dv_over_v_sd=0.03),
    "axisymmetric, dV/V = 0.35": Observation(state="axisymmetric", dv_over_v=0.35, dv_over_v_sd=0.03),
}


def main(seed=4):
    rows = []
    for obs_name, obs in OBSERVATIONS.items():
        for prior_name, nu_range in PRIORS.items():
            post = infer(Problem(obs, LawsForward(), Priors(poisson_range=nu_range)), seed=seed)
            x = post.samples["d_over_r"]
            info = post.checks["poisson_information"]
            rows.append({
                "observation": obs_name,
                "nu prior": prior_name,
                "d/R median": float(np.median(x)),
                "d/R q05": float(np.quantile(x, 0.05)),
                "d/R q95": float(np.quantile(x, 0.95)),
                "nu sd ratio": info["sd_ratio"],
                "nu KL nats": info["kl_nats"],
            })
    return rows


if __name__ == "__main__":
    import pandas as pd

    print(pd.DataFrame(main()).to_string(index=False, float_format=lambda v: f"{v:.4g}"))
