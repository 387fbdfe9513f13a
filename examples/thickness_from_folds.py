"""Estimate a shell's thickness from its fold count.

What it shows: the core use of shellinfer's inversion with the paper's published laws
(Quilliet, Eur. Phys. J. E 35, 48 (2012)): a capsule of radius R = 40 +- 2 um, deeply deflated
(DeltaV/V = 0.60 +- 0.03), shows a polygonal depression with W = 9 s-cones (counted +- 0.5).
The fold law W = 0.940 (d/R)^-1/2 gives d/R ~ (0.94 / 9)^2 = 0.011, i.e. d ~ 0.44 um; the posterior
adds the law's +-1 scatter, the count's error and R's error. Without a pressure the Young modulus is
not identified (at imposed volume it does not change the shape), and nu barely moves from its prior.

Run:  python examples/thickness_from_folds.py
"""

from shellinfer.forward import LawsForward
from shellinfer.inference import Observation, Problem, infer


def main(seed=1):
    obs = Observation(folds=9, folds_sd=0.5, dv_over_v=0.60, dv_over_v_sd=0.03, radius_um=40.0, radius_sd_um=2.0)
    post = infer(Problem(obs, LawsForward()), seed=seed)
    return post


if __name__ == "__main__":
    post = main()
    print(post.summary()[["quantity", "unit", "median", "q05", "q95", "identified"]].to_string(index=False))
    t = post.to_json_dict()["parameters"]["thickness_um"]
    print(f"\nthickness d = {t['median']:.2f} um (90 % interval {t['q05']:.2f} .. {t['q95']:.2f} um)")
    for flag in post.flags:
        print("warning:", flag)
