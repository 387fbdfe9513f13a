"""`shellinfer analyse IMAGE --pixel-size-um X`: micrograph -> measurement -> posterior -> report.

Measures the image with ``shellinfer.image.measure_image``, turns the chosen capsule's row into an
:class:`~shellinfer.inference.Observation` (any data option given on the command line overrides the
measured value), and writes DIR/summary.json (with ``measurement``), DIR/report.html (with the
overlay), DIR/overlay.png and DIR/chain.npz.
"""

from __future__ import annotations

import base64
import logging
import math
import os

from .infer import add_inference_arguments, observation_from_args, prepare_out, problem_from_args, sample_from_args, write_outputs

log = logging.getLogger(__name__)


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "analyse",
        help="measure a micrograph and infer d/R, nu (and Y3D) with a report",
        description="Measure one capsule on a micrograph (fold count W, dV/V, state, radius) and invert it.",
    )
    p.add_argument("image", metavar="IMAGE", help="micrograph (PNG, TIFF or JPEG)")
    p.add_argument("--pixel-size-um", type=float, required=True, metavar="X", help="pixel size in micrometres")
    p.add_argument("--capsule", type=int, default=None, metavar="K", help="which measured capsule (0-based; default: the first measured without error)")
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


def run(args) -> int:
    from ..errors import InputError, MeasurementError

    if not (_finite(args.pixel_size_um) and args.pixel_size_um > 0):
        raise InputError(f"--pixel-size-um must be positive, got {args.pixel_size_um}")
    try:
        from .. import image as image_pkg
        measure_image = getattr(image_pkg, "measure_image")
        write_overlay = getattr(image_pkg, "write_overlay")
    except (ImportError, AttributeError):
        raise MeasurementError("the image module (shellinfer.image.measure_image) is not available in this installation") from None

    path = args.image
    try:  # an unreadable file is bad input (exit 2), a readable image without a capsule is not
        from ..image.io import read_pages
    except ImportError:
        read_pages = None
    if not os.path.isfile(path):
        raise InputError(f"{path}: no such image file")
    if read_pages is not None:
        try:
            read_pages(path)
        except MeasurementError as exc:
            raise InputError(str(exc)) from None

    measurements = list(measure_image(path, pixel_size_um=args.pixel_size_um))
    if not measurements:
        raise MeasurementError(f"{path}: no capsule found")
    if args.capsule is not None:
        if not (0 <= args.capsule < len(measurements)):
            raise InputError(f"--capsule {args.capsule}: the image has {len(measurements)} measured capsule(s)")
        chosen = measurements[args.capsule]
    else:
        good = [m for m in measurements if getattr(m, "status", "ok") != "error"]
        if not good:
            raise MeasurementError(f"{path}: {measurements[0].error or 'measurement failed'}")
        chosen = good[0]
        if len(measurements) > 1:
            log.warning("%s: %d capsules measured; analysing the first usable one (choose with --capsule)", path, len(measurements))
    if getattr(chosen, "status", "ok") == "error":
        raise MeasurementError(f"{path}: capsule {args.capsule}: {chosen.error}")
    row = _jsonable_row(chosen.to_row(args.pixel_size_um))

    observation = observation_from_args(args, observation_base(chosen, row))
    problem = problem_from_args(args, observation)
    out = prepare_out(args.out)
    overlay = os.path.join(out, "overlay.png")
    overlay_b64 = None
    try:
        write_overlay(path, [chosen], overlay)
        with open(overlay, "rb") as f:
            overlay_b64 = base64.b64encode(f.read()).decode("ascii")
    except (OSError, MeasurementError) as exc:  # the report says so; the inversion still runs
        log.warning("could not write the overlay: %s", exc)
    post = sample_from_args(args, problem)
    measurement = {"image": os.path.abspath(path), "pixel_size_um": args.pixel_size_um, **row}
    write_outputs(
        args,
        post,
        extra={"measurement": measurement},
        report_kw={"title": f"shellinfer analyse: {os.path.basename(path)}", "measurement": measurement, "overlay_png_b64": overlay_b64},
    )
    return 0
