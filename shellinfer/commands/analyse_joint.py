"""The joint inference of an analysed batch: DIR/batch/summary.json and DIR/batch/report.html.

Capsules of one synthesis share the wall thickness d and the material; each keeps its own radius and
dV/V (shellinfer.inference.batch). The capsules' own posteriors, already computed, are reused.
"""

from __future__ import annotations

import os


def joint_inference(args, posts, capsules, rows, failed=()) -> None:
    """Invert ``posts`` (single-capsule Posteriors of ``capsules``) jointly; write and print the result."""
    from ..inference import SamplerSettings, write_json
    from ..inference.batch import infer_batch
    from ..report.batch_html import write_batch_report
    from .infer import prepare_out

    labels = [row["folder"] for row in rows if row["status"] == "ok"]
    first = posts[0].problem
    settings = SamplerSettings(nwalkers=args.walkers, max_steps=args.max_steps, min_steps=min(1000, args.max_steps))
    batch = infer_batch(
        [p.problem.observation for p in posts], first.forward, first.priors, seed=args.seed, settings=settings,
        population_spread=args.population_spread, likelihood_settings=first.likelihood_settings,
        capsule_posteriors=posts, labels=labels,
    )
    out = prepare_out(os.path.join(args.out, "batch"))
    doc = batch.to_json_dict()
    doc["inputs"] = [{"file": os.path.basename(c.path), "capsule": c.index, "folder": f} for c, f in zip(capsules, labels)]
    write_json(os.path.join(out, "summary.json"), doc)
    if not args.no_report:
        write_batch_report(os.path.join(out, "report.html"), batch, title=f"shellinfer batch: {len(posts)} capsules",
                           folders=labels, failed=failed)
    print(joint_line(doc))
    print(f"consistency: {batch.verdict}")
    for flag in batch.flags:
        if flag != batch.verdict:
            print(f"warning: {flag}")
    print(f"wrote {out}/summary.json" + ("" if args.no_report else ", report.html"))


def joint_line(doc: dict) -> str:
    q = doc["parameters"]["thickness_um"]
    if not q["identified"]:
        return f"joint d: not identified ({q['reason']})"
    return f"joint d = {q['median']:.3g} um (90 %: {q['q05']:.3g} .. {q['q95']:.3g}) from {doc['n_capsules']} capsules"
