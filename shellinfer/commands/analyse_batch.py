"""`shellinfer analyse` on a batch: every capsule of every image, a combined table, a joint inference.

Layout of DIR (see shellinfer.commands.analyse): one folder per capsule with the single-capsule
outputs, capsules.csv, and batch/ with the joint inference when two or more capsules were inverted.
A file or capsule that fails is one row of capsules.csv with its reason, and one stderr line; the
exit status is the most severe of all (errors module).
"""

from __future__ import annotations

import logging
import os
import sys

from ..errors import EXIT_FAILED, EXIT_OK, ShellInferError, reason_for

log = logging.getLogger(__name__)

#: Fewest inverted capsules for a joint inference of the batch.
BATCH_MIN_CAPSULES_FOR_JOINT = 2

#: Columns of capsules.csv, in order (units in the names).
COLUMNS = (
    "file", "capsule", "status", "error", "state", "folds", "folds_sd", "dv_over_v", "dv_over_v_sd",
    "radius_um", "radius_sd_um", "thickness_um_median", "thickness_um_q05", "thickness_um_q95",
    "d_over_r_median", "d_over_r_q05", "d_over_r_q95", "warnings", "folder",
)


def _error_row(path, index, message) -> dict:
    return {"file": os.path.basename(path), "capsule": index, "status": "error", "error": reason_for(path, message)}


def _posterior_row(capsule, post, folder) -> dict:
    obs = post.problem.observation
    row = {"file": os.path.basename(capsule.path), "capsule": capsule.index, "status": "ok", "error": "",
           "state": obs.effective_state, "folds": obs.folds, "folds_sd": obs.folds_sd,
           "dv_over_v": obs.dv_over_v, "dv_over_v_sd": obs.dv_sd_used, "radius_um": obs.radius_um,
           "radius_sd_um": obs.radius_sd_um, "warnings": len(post.flags), "folder": folder}
    for name in ("thickness_um", "d_over_r"):
        q = post.parameter_json(name)
        for key in ("median", "q05", "q95"):
            row[f"{name}_{key}"] = q.get(key)
    return row


def capsule_line(row: dict) -> str:
    """One stdout line per capsule: what was measured and the thickness found."""
    head = f"{row['file']} capsule {row['capsule']}: "
    if row["status"] != "ok":
        return head + f"not inverted ({row['error']})"
    words = [row["state"]]
    if row.get("folds"):
        words.append(f"W = {row['folds']:g}")
    if row.get("dv_over_v") is not None:
        words.append(f"dV/V = {row['dv_over_v']:.2f}")
    text = head + ", ".join(words)
    if row.get("thickness_um_median") is not None:
        text += (f" -> d = {row['thickness_um_median']:.3g} um (90 %: {row['thickness_um_q05']:.3g} .. "
                 f"{row['thickness_um_q95']:.3g})")
    else:
        text += " -> d not identified"
    return text


def _invert_all(args, paths, measure_file, analyse_capsule):
    """(rows, posteriors, capsules, status) over every file and capsule, failures isolated."""
    rows, posts, inverted, status = [], [], [], EXIT_OK
    for path in paths:
        capsules, error = measure_file(path, args.pixel_size_um)
        if error is not None:
            status = max(status, error.exit_code)
            sys.stderr.write(f"shellinfer: {error}\n")
            rows.append(_error_row(path, "", str(error)))
            continue
        several = len(capsules) > 1
        for capsule in capsules:
            folder = capsule.label(several)
            try:
                if getattr(capsule.measurement, "status", "ok") == "error":
                    raise _CapsuleFailed(capsule.measurement.error or "measurement failed")
                post = analyse_capsule(args, capsule, os.path.join(args.out, folder), quiet=True)
            except (ShellInferError, _CapsuleFailed) as exc:
                code = getattr(exc, "exit_code", EXIT_FAILED)
                status = max(status, code)
                message = f"{path}: capsule {capsule.index}: {exc}"
                sys.stderr.write(f"shellinfer: {message}\n")
                row = _error_row(path, capsule.index, message)
            else:
                row = _posterior_row(capsule, post, folder)
                posts.append(post)
                inverted.append(capsule)
            rows.append(row)
            print(capsule_line(row))
    return rows, posts, inverted, status


class _CapsuleFailed(Exception):
    """A capsule the image module marked as not measurable (exit status 1)."""

    exit_code = EXIT_FAILED


def _write_table(rows, path) -> None:
    import pandas as pd

    from ..fileio import atomic_write_bytes

    frame = pd.DataFrame(rows).reindex(columns=list(COLUMNS))
    atomic_write_bytes(path, frame.to_csv(index=False).encode())


def run_batch(args, paths, measure_file, analyse_capsule) -> int:
    from .infer import prepare_out

    prepare_out(args.out)
    rows, posts, inverted, status = _invert_all(args, paths, measure_file, analyse_capsule)
    table = os.path.join(args.out, "capsules.csv")
    _write_table(rows, table)
    print(f"{len(posts)} of {len(rows)} capsule(s) inverted; wrote {table}")
    if args.no_joint:
        return status
    if len(posts) < BATCH_MIN_CAPSULES_FOR_JOINT:
        log.warning("fewer than %d capsules inverted: no joint inference", BATCH_MIN_CAPSULES_FOR_JOINT)
        return max(status, EXIT_FAILED) if not posts else status
    from .analyse_joint import joint_inference

    failed = [(r["file"] + (f" capsule {r['capsule']}" if r["capsule"] != "" else ""), r["error"])
              for r in rows if r["status"] != "ok"]
    joint_inference(args, posts, inverted, rows, failed)
    return status

