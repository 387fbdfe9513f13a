"""``shellinfer measure IMAGE... --out results.csv``: one CSV row per capsule (see docs/image.md)."""

from __future__ import annotations

import logging
import math
import sys
from pathlib import Path

log = logging.getLogger(__name__)


def register(subparsers):
    p = subparsers.add_parser("measure", help="measure capsules, depression rim, dV/V and fold count W in micrographs",
                              description="Measure every capsule of each image (PNG, TIFF 8/16 bit incl. multi-page, "
                                          "JPEG): outline, depression rim, dV/V of the inverted cap, fold count W.")
    p.add_argument("images", nargs="+", metavar="IMAGE", help="image files")
    p.add_argument("--pixel-size-um", type=float, default=None, metavar="X",
                   help="pixel size in micrometres: adds *_um length columns")
    p.add_argument("--overlays", type=Path, default=None, metavar="DIR", help="write one overlay PNG per image page here")
    p.add_argument("--out", type=Path, required=True, help="results CSV (written atomically)")
    p.add_argument("--seed", type=int, default=0, help="seed of the rim detector's null paths")
    p.set_defaults(func=run)


def _write_csv(rows, path: Path):
    import pandas as pd

    from ..fileio import atomic_write_bytes

    atomic_write_bytes(path, pd.DataFrame(rows).to_csv(index=False).encode())


def capsule_phrase(m, pixel_size_um=None) -> str:
    """A capsule in a few words: state, W, dV/V, radius (the per-image summary line)."""
    words = [m.state or "unknown"]
    if m.state == "polygonal" and m.folds is not None:
        sd = m.folds_sd if math.isfinite(m.folds_sd) else 0.0
        words.append(f"W = {m.folds}" + (f" (sd {sd:.1f})" if sd > 0 else ""))
    if m.state in ("axisymmetric", "polygonal") and math.isfinite(m.dv_over_v):
        words.append(f"dV/V = {m.dv_over_v:.2f}")
    if math.isfinite(m.capsule_radius_px):
        words.append(f"R = {m.capsule_radius_px * pixel_size_um:.3g} um" if pixel_size_um
                     else f"R = {m.capsule_radius_px:.0f} px")
    return ", ".join(words)


def image_summary(path, ms, pixel_size_um=None) -> str:
    """One line per image: how many capsules and what each is."""
    ok = [m for m in ms if m.status == "ok"]
    head = f"{Path(path).name}: {len(ok)} capsule{'s' if len(ok) != 1 else ''}"
    if len(ms) > len(ok):
        head += f" ({len(ms) - len(ok)} not measurable)"
    return head + (": " + "; ".join(capsule_phrase(m, pixel_size_um) for m in ok) if ok else "")


def total_summary(n_images, rows, n_failed_images) -> str:
    ok = [r for r in rows if r["status"] == "ok"]
    states = {}
    for r in ok:
        states[r["state"] or "unknown"] = states.get(r["state"] or "unknown", 0) + 1
    kinds = ", ".join(f"{n} {k}" for k, n in sorted(states.items()))
    line = f"measured {n_images} image{'s' if n_images != 1 else ''}: {len(ok)} capsule{'s' if len(ok) != 1 else ''}"
    line += f" ({kinds})" if kinds else ""
    return line + (f"; {n_failed_images} image{'s' if n_failed_images != 1 else ''} failed" if n_failed_images else "")


def run(args) -> int:
    from ..errors import EXIT_FAILED, EXIT_OK, InputError, MeasurementError, reason_for
    from ..image import CapsuleMeasurement, measure_image, read_pages, write_overlay

    px = args.pixel_size_um
    if px is not None and not (px > 0 and math.isfinite(px)):
        raise InputError(f"--pixel-size-um must be a positive number, got {px}")
    rows, status, n_failed = [], EXIT_OK, 0
    for path in args.images:
        try:
            ms = measure_image(path, pixel_size_um=px, seed=args.seed)
        except MeasurementError as exc:  # this file fails (exit 2 if unreadable, else 1); the others go on
            n_failed += 1
            status = max(status, exc.exit_code)
            msg = str(exc)
            sys.stderr.write(f"shellinfer: {msg}\n")
            rows.append(CapsuleMeasurement(file=str(path), status="error", error=reason_for(path, msg)).to_row(px))
            continue
        rows.extend(m.to_row(px) for m in ms)
        if args.overlays is not None:
            _write_overlays(path, ms, args.overlays, read_pages, write_overlay)
        for m in ms:
            if m.status != "ok":
                status = max(status, EXIT_FAILED)
                sys.stderr.write(f"shellinfer: {path}: page {m.page + 1}: {m.error}\n")
        print(image_summary(path, ms, px))
    _write_csv(rows, args.out)
    print(total_summary(len(args.images), rows, n_failed) + f"; wrote {args.out}")
    return status


def _write_overlays(path, ms, folder, read_pages, write_overlay) -> None:
    pages = sorted({m.page for m in ms})
    imgs = read_pages(path) if len(pages) > 1 else None
    for pg in pages:
        name = Path(path).stem + (f"_p{pg + 1}" if len(pages) > 1 else "") + "_overlay.png"
        write_overlay(imgs[pg] if imgs else path, ms, folder / name, page=pg)
