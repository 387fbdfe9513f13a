"""Render a shellinfer report and photograph it in a headless Chromium, to check the layout by eye.

Three ways to get the report (each writes DIR/report.html, then DIR/report.png):

    # 1. a quick inference from typed-in data (any `shellinfer infer` options after --)
    python examples/report_screenshot.py --out /tmp/shot -- --folds 9 --dv-over-v 0.6 --radius-um 20

    # 2. a micrograph through `shellinfer analyse` (measurement, overlay, inference)
    python examples/report_screenshot.py --out /tmp/shot --image examples/data/capsule_polygonal.png --pixel-size-um 0.25

    # 3. re-render an existing output folder with the current report code (its chain is re-used
    #    through --resume, so nothing is re-sampled when the saved chain had converged)
    python examples/report_screenshot.py --out /tmp/shot --from /tmp/rep1

Options: --window W H (default 1200 2400: the first screen and a half of an A4 page at 96 dpi),
--chromium PATH (default: the first of chromium, chromium-browser, google-chrome on PATH). Install
Chromium with `apt-get install chromium` (Debian/Ubuntu). The PNG is what a reader sees on opening
the report; look at it (and at DIR/overlay.png at 1:1 for an analysed image) before trusting a layout
change. Quick runs use 16 walkers and at most 1500 steps.
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
from pathlib import Path

#: Sampler options of the quick runs: fast, enough for a layout check (not for results).
QUICK = ["--walkers", "16", "--max-steps", "1500"]

#: Observation fields of summary.json and the `shellinfer infer` option that sets each.
_OPTIONS = {
    "folds": "--folds",
    "folds_sd": "--folds-sd",
    "dv_over_v": "--dv-over-v",
    "dv_over_v_sd": "--dv-sd",
    "state": "--state",
    "radius_um": "--radius-um",
    "radius_sd_um": "--radius-sd-um",
    "pressure_pa": "--pressure-pa",
    "pressure_sd_pa": "--pressure-sd-pa",
}


def rerender_argv(folder: Path, out: Path) -> list[str]:
    """The `shellinfer` command line that re-renders ``folder`` into ``out`` from its saved chain."""
    doc = json.loads((folder / "summary.json").read_text())
    common = ["--seed", str(doc["seed"]), "--walkers", str(doc["sampler"]["nwalkers"]),
              "--forward", doc["forward_model"]["name"], "--resume", str(folder / "chain.npz"), "--out", str(out)]
    m = doc.get("measurement")
    if m:  # analyse: the image is measured again, the chain re-used
        return ["analyse", str(m["image"]), "--pixel-size-um", str(m["pixel_size_um"]), *common]
    argv = ["infer"]
    for field, option in _OPTIONS.items():
        value = doc["observation"].get(field)
        if value is not None:
            argv += [option, str(value)]
    return argv + common


def screenshot(html: Path, png: Path, window: tuple[int, int], chromium: str) -> None:
    """Headless Chromium screenshot of ``html`` (a local file) into ``png``."""
    cmd = [chromium, "--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars",
           f"--screenshot={png}", f"--window-size={window[0]},{window[1]}", html.resolve().as_uri()]
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, timeout=120)


def _chromium(path: str | None) -> str:
    for name in ([path] if path else ["chromium", "chromium-browser", "google-chrome"]):
        found = shutil.which(name)
        if found:
            return found
    sys.exit("no Chromium found: install it (apt-get install chromium) or pass --chromium PATH")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", required=True, type=Path, help="folder for the report and report.png")
    src = ap.add_mutually_exclusive_group()
    src.add_argument("--from", dest="source", type=Path, help="re-render this shellinfer output folder")
    src.add_argument("--image", type=Path, help="analyse this micrograph")
    ap.add_argument("--pixel-size-um", type=float, default=0.25, help="pixel size for --image (default 0.25)")
    ap.add_argument("--window", type=int, nargs=2, default=(1200, 2400), metavar=("W", "H"))
    ap.add_argument("--chromium", help="Chromium executable")
    ap.add_argument("infer_args", nargs="*", help="`shellinfer infer` options (after --) for a quick inference")
    args = ap.parse_args(argv)
    chromium = _chromium(args.chromium)

    from shellinfer.cli import main as shellinfer

    if args.source:
        cli = rerender_argv(args.source, args.out)
    elif args.image:
        cli = ["analyse", str(args.image), "--pixel-size-um", str(args.pixel_size_um), "--out", str(args.out), *QUICK]
    else:
        cli = ["infer", *(args.infer_args or ["--folds", "9", "--dv-over-v", "0.6", "--radius-um", "20"]), "--out", str(args.out), *QUICK]
    rc = shellinfer(cli)
    if rc != 0:
        return rc
    png = args.out / "report.png"
    screenshot(args.out / "report.html", png, tuple(args.window), chromium)
    print(f"wrote {png}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
