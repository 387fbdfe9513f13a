"""`shellinfer analyse IMAGE... --pixel-size-um X --out DIR`: micrographs -> measurement -> posterior -> report.

One image with one capsule: DIR/summary.json (with ``measurement``), DIR/report.html (with the
overlay), DIR/overlay.png and DIR/chain.npz, as `shellinfer infer` writes them.

Several images, a folder of images, or an image holding several capsules (a batch): the same four
files per capsule under DIR/<image stem>[_c<K>]/, DIR/capsules.csv (one row per capsule and per
file that could not be measured), and, when two or more capsules could be inverted, the joint
inference of the batch (capsules of one synthesis share the wall thickness d and the material):
DIR/batch/summary.json and DIR/batch/report.html. A file that cannot be read or measured is marked
in capsules.csv and on stderr; the others go on (exit status: README, "Command line").
"""

from __future__ import annotations

import base64
import glob
import logging
import math
import os
from dataclasses import dataclass

from .infer import add_inference_arguments, observation_from_args, prepare_out, problem_from_args, sample_from_args, write_outputs

log = logging.getLogger(__name__)

#: Image files taken from a folder given as input.
IMAGE_SUFFIXES = (".png", ".tif", ".tiff", ".jpg", ".jpeg")


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "analyse",
        help="measure micrographs and infer d, d/R, nu (and Y3D) with reports; a batch jointly",
        description="Measure each capsule on micrographs (fold count W, dV/V, state, radius) and invert it; "
                    "several capsules are also inverted jointly (one wall thickness d for the batch).",
    )
    p.add_argument("images", nargs="+", metavar="IMAGE", help="micrographs (PNG, TIFF or JPEG), folders of them, or glob patterns")
    p.add_argument("--pixel-size-um", type=float, required=True, metavar="X", help="pixel size in micrometres")
    p.add_argument("--capsule", type=int, default=None, metavar="K",
                   help="one image: analyse only its capsule K (0-based; default: every measured capsule)")
    p.add_argument("--no-joint", action="store_true", help="a batch: per-capsule inversions only, no joint inference")
    p.add_argument("--population-spread", action="store_true",
                   help="a batch: let the wall thickness vary from capsule to capsule (log-normal spread, inferred)")
    add_inference_arguments(p, measured=True)
    p.set_defaults(func=run)


def _finite(v):
    return v is not None and isinstance(v, (int, float)) and math.isfinite(v)


def observation_base(measurement, row: dict) -> dict:
    """Observation fields from one CapsuleMeasurement and its ``to_row`` dict (um columns)."""
    state = getattr(measurement, "state", None) or None
    if state == "unknown":
        from ..errors import MeasurementError

        raise MeasurementError(f"the capsule could not be measured ({row.get('error') or 'state unknown'}); "
                               "nothing to invert")
    base = {"state": state}
    if state == "polygonal" and _finite(measurement.folds):
        base["folds"] = float(measurement.folds)
        if _finite(measurement.folds_sd) and measurement.folds_sd > 0:
            base["folds_sd"] = float(measurement.folds_sd)
    if state != "spherical" and _finite(measurement.dv_over_v):
        base["dv_over_v"] = float(measurement.dv_over_v)
        if _finite(measurement.dv_over_v_sd) and measurement.dv_over_v_sd > 0:
            base["dv_over_v_sd"] = float(measurement.dv_over_v_sd)
    r, rsd = row.get("capsule_radius_um"), row.get("capsule_radius_sd_um")
    if _finite(r) and r > 0:
        base["radius_um"] = float(r)
        if _finite(rsd) and rsd > 0:
            base["radius_sd_um"] = float(rsd)
    return base


def _jsonable_row(row: dict) -> dict:
    out = {}
    for k, v in row.items():
        if hasattr(v, "item"):
            v = v.item()
        if isinstance(v, float) and not math.isfinite(v):
            v = None
        out[k] = v if isinstance(v, (int, float, str, bool, type(None))) else str(v)
    return out


# ---- inputs ------------------------------------------------------------------------------------


def expand_inputs(items) -> list[str]:
    """Image paths from the command line: files as given, folders' image files, glob patterns
    (for shells that do not expand them). A name that matches nothing stays, to be reported."""
    out = []
    for item in items:
        if os.path.isdir(item):
            out.extend(sorted(os.path.join(item, f) for f in os.listdir(item) if f.lower().endswith(IMAGE_SUFFIXES)))
        elif not os.path.exists(item) and glob.has_magic(item):
            out.extend(sorted(glob.glob(item)))
        else:
            out.append(item)
    if not out:
        from ..errors import InputError

        raise InputError(f"no image files in {' '.join(items)}")
    return out


@dataclass(frozen=True)
class Capsule:
    """One measured capsule to invert: its file, index on that file, measurement and CSV row."""

    path: str
    index: int
    measurement: object
    row: dict

    def label(self, several_on_file: bool) -> str:
        stem = os.path.splitext(os.path.basename(self.path))[0]
        return f"{stem}_c{self.index}" if several_on_file else stem


def measure_file(path, pixel_size_um):
    """(capsules, error): the file's measured capsules, or the MeasurementError that stopped it
    (its exit_code: 2 unreadable, 1 no capsule)."""
    from ..errors import MeasurementError
    from ..image import measure_image

    try:
        ms = list(measure_image(path, pixel_size_um=pixel_size_um))
    except MeasurementError as exc:
        return [], exc
    if not ms:
        return [], MeasurementError(f"{path}: no capsule found")
    return [Capsule(path, k, m, _jsonable_row(m.to_row(pixel_size_um))) for k, m in enumerate(ms)], None


# ---- one capsule -------------------------------------------------------------------------------


def _overlay_b64(path, measurement, out, pixel_size_um) -> str | None:
    from ..errors import MeasurementError
    from ..image import write_overlay

    overlay = os.path.join(out, "overlay.png")
    try:
        write_overlay(path, [measurement], overlay, pixel_size_um=pixel_size_um)
        with open(overlay, "rb") as f:
            return base64.b64encode(f.read()).decode("ascii")
    except (OSError, MeasurementError) as exc:  # the report says so; the inversion still runs
        log.warning("could not write the overlay: %s", exc)
        return None


def analyse_capsule(args, capsule: Capsule, out: str, *, quiet: bool = False):
    """Invert one measured capsule into ``out``; returns its Posterior."""
    observation = observation_from_args(args, observation_base(capsule.measurement, capsule.row))
    problem = problem_from_args(args, observation)
    prepare_out(out)
    overlay_b64 = _overlay_b64(capsule.path, capsule.measurement, out, args.pixel_size_um)
    post = sample_from_args(args, problem)
    measurement = {"image": os.path.abspath(capsule.path), "pixel_size_um": args.pixel_size_um, **capsule.row}
    write_outputs(
        args,
        post,
        out=out,
        quiet=quiet,
        extra={"measurement": measurement},
        report_kw={"title": f"shellinfer analyse: {os.path.basename(capsule.path)}", "measurement": measurement,
                   "overlay_png_b64": overlay_b64},
    )
    return post


# ---- the command -------------------------------------------------------------------------------


def _check_args(args) -> None:
    from ..errors import InputError

    if not (_finite(args.pixel_size_um) and args.pixel_size_um > 0):
        raise InputError(f"--pixel-size-um must be positive, got {args.pixel_size_um}")


def _single(args, capsules) -> int:
    """One image: the chosen capsule (``--capsule``, else the first measured without error) into DIR."""
    from ..errors import InputError, MeasurementError

    path = capsules[0].path
    if args.capsule is not None:
        if not (0 <= args.capsule < len(capsules)):
            raise InputError(f"--capsule {args.capsule}: the image has {len(capsules)} measured capsule(s)")
        chosen = capsules[args.capsule]
    else:
        good = [c for c in capsules if getattr(c.measurement, "status", "ok") != "error"]
        if not good:
            raise MeasurementError(f"{path}: {capsules[0].measurement.error or 'measurement failed'}")
        chosen = good[0]
    if getattr(chosen.measurement, "status", "ok") == "error":
        raise MeasurementError(f"{path}: capsule {args.capsule}: {chosen.measurement.error}")
    analyse_capsule(args, chosen, prepare_out(args.out))
    return 0


def run(args) -> int:
    _check_args(args)
    paths = expand_inputs(args.images)
    if len(paths) == 1:
        capsules, error = measure_file(paths[0], args.pixel_size_um)
        if error is not None:
            raise error
        if len(capsules) == 1 or args.capsule is not None:
            return _single(args, capsules)
    from .analyse_batch import run_batch

    return run_batch(args, paths, measure_file, analyse_capsule)
