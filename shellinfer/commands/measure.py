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


def run(args) -> int:
    from ..errors import InputError, MeasurementError
    from ..image import CapsuleMeasurement, measure_image, read_pages, write_overlay

    px = args.pixel_size_um
    if px is not None and not (px > 0 and math.isfinite(px)):
        raise InputError(f"--pixel-size-um must be a positive number, got {px}")
    rows, failed = [], 0
    for path in args.images:
        try:
            ms = measure_image(path, pixel_size_um=px, seed=args.seed)
        except MeasurementError as exc:
            failed += 1
            msg = str(exc)
            sys.stderr.write(f"shellinfer: {msg}\n")
            reason = msg[len(str(path)) + 2:] if msg.startswith(f"{path}: ") else msg
            rows.append(CapsuleMeasurement(file=str(path), status="error", error=reason).to_row(px))
            continue
        rows.extend(m.to_row(px) for m in ms)
        if args.overlays is not None:
            pages = sorted({m.page for m in ms})
            imgs = read_pages(path) if len(pages) > 1 else None
            for pg in pages:
                name = Path(path).stem + (f"_p{pg + 1}" if len(pages) > 1 else "") + "_overlay.png"
                write_overlay(imgs[pg] if imgs else path, ms, args.overlays / name, page=pg)
        for m in ms:
            if m.status != "ok":
                failed += 1
                sys.stderr.write(f"shellinfer: {path}: page {m.page + 1}: {m.error}\n")
    _write_csv(rows, args.out)
    log.info("%d row(s) written to %s", len(rows), args.out)
    return 1 if failed else 0
