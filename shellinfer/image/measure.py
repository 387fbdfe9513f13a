"""Measure every capsule of a micrograph: outline, depression rim, dV/V and the fold count W."""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field, fields, replace

import numpy as np

from ..conventions import FOLDS_MIN
from ..errors import MeasurementError
from .folds import CreaseCount, band_corners, count_creases, count_folds
from .pattern import PATTERN_HI, count_pattern
from .io import read_pages
from .outline import find_candidates, refine_outline
from .fitting import fit_fourier
from .rim import CLIPPED_MIN, RIM_SEARCH_LO, find_band_rim, find_rim, fourier_order, radial_bin
from .tilt import estimate_tilt, rim_in_frame

log = logging.getLogger(__name__)

#: dV/V's sd where the rim radius bounds it on one side only (censored towards R, dv_over_v_cap gives no
#: finite sd): half of dV/V's range.
UNBOUNDED_DV_SD = 0.5

NAN = float("nan")
# Outline harmonic (order >= 2, relative to R) above which the silhouette is not a sphere's: the depression
# reaches the outline. Solver shells (gamma 9330): 0.5 % with the rim at 0.89 R, 1.1 % at 0.92 R, 3.6-4.8 %
# deeper; spheres and procedural dimples (silhouette exactly round) at most 0.7 % (matte edge bias).
OUTLINE_MODULATION_MAX = 0.01
# W read from a k-fold outline (k >= 3) alone: k = W on the solver's deep states, but it could be a multiple or
# divisor of W, hence the fold sd and the confidence given to such a count.
OUTLINE_FOLDS_SD = 1.0
OUTLINE_FOLDS_CONFIDENCE = 0.5
# Smallest folds_sd of a W counted without a traced rim (creases, the fold pattern, the outline): their
# p(W) saturates (sd ~ 0) at the evidence such patterns give, while on the development corpus the pattern's
# W is within +-1 of the truth on about 90 % of the capsules it counts (docs/image_validation.md).
UNTRACED_FOLDS_SD = 1.0
# Folds between the rim's count and the fold pattern's (pattern.count_pattern) from which the pattern's is
# taken: one fold is the counts' usual scatter (a rounded corner merged or split).
PATTERN_DISAGREEMENT = 2


def dv_over_v_cap(rim_radius, radius, rim_radius_sd=0.0, radius_sd=0.0):
    """Volume change of an inverted spherical cap and its propagated sd (Quilliet 2012 sec. 3).

    theta = asin(rho), rho = r_rim / R;  dV/V = (1 - cos theta)^2 (2 + cos theta) / 2;
    d(dV/V)/d rho = 3 rho^3 / (2 sqrt(1 - rho^2));  sd(rho)^2 = (sd_r / R)^2 + (rho sd_R / R)^2.
    Returns (theta, dV/V, sd); rho >= 1 (rim at the outline) gives theta = pi/2 and an infinite sd.
    """
    rho = rim_radius / radius
    if not np.isfinite(rho) or rho <= 0:
        return NAN, NAN, NAN
    if rho >= 1.0:
        return math.pi / 2, 1.0, math.inf
    th = math.asin(rho)
    dv = dv_over_v_angle(th, 0.0)[0]
    sd_rho = math.hypot(rim_radius_sd / radius, rho * radius_sd / radius)
    return th, dv, 1.5 * rho ** 3 / math.sqrt(1 - rho * rho) * sd_rho


@dataclass(frozen=True)
class CapsuleMeasurement:
    """One capsule of one page. Lengths in pixels; angles counter-clockwise from +x with y up.

    status "ok" or "error" (then ``error`` says why). state: "spherical", "axisymmetric", "polygonal", or
    "unknown" when the outline was measured but the depression could not be examined (e.g. a capsule cut
    by the image border; ``error`` then carries that note).
    """

    file: str
    page: int = 0
    status: str = "ok"
    error: str = ""
    capsule_x_px: float = NAN
    capsule_y_px: float = NAN
    capsule_radius_px: float = NAN
    capsule_radius_sd_px: float = NAN
    near_border: bool = False
    rim_x_px: float = NAN
    rim_y_px: float = NAN
    rim_radius_px: float = NAN
    rim_radius_sd_px: float = NAN
    rim_angle_rad: float = NAN
    dv_over_v: float = NAN
    dv_over_v_sd: float = NAN
    folds: int | None = None
    folds_sd: float = NAN
    folds_confidence: float = NAN
    state: str = ""
    fold_angles_rad: tuple = field(default=())
    rim_modulation: float = NAN  # rms of r(phi) - r0 (harmonics >= 2) relative to r0
    rim_clipped_fraction: float = 0.0  # azimuths with the rim at the outer search limit (see docs/image.md)
    outline_modulation: float = 0.0  # largest significant outline harmonic (order >= 2) relative to R
    # Tilt of the dimple axis from the line of sight (rim seen as an ellipse, see docs/image.md "Tilt"):
    # angle, sd, the image direction the axis leans to, the rim's axis ratio b / a (= cos tilt).
    # NaN without a rim; tilt_used says whether the rim radius, dV/V and W were read in the tilted frame.
    tilt_rad: float = NAN
    tilt_sd_rad: float = NAN
    tilt_azimuth_rad: float = NAN
    rim_axis_ratio: float = NAN
    tilt_used: bool = False
    # For the overlay, not the CSV: the rim curve as found and the fold tips, image points (x, y) in px.
    rim_curve_px: tuple = field(default=(), repr=False)
    fold_tips_px: tuple = field(default=(), repr=False)

    _NOT_IN_CSV = ("rim_curve_px", "fold_tips_px")
    _LENGTHS = ("capsule_x", "capsule_y", "capsule_radius", "capsule_radius_sd", "rim_x", "rim_y",
                "rim_radius", "rim_radius_sd")

    def to_row(self, pixel_size_um: float | None = None) -> dict:
        """CSV row: every field (fold angles as a ';'-joined list), plus ``*_um`` lengths given a pixel size."""
        row = {}
        for f in fields(self):
            if f.name in self._NOT_IN_CSV:
                continue
            v = getattr(self, f.name)
            if f.name == "fold_angles_rad":
                v = ";".join(f"{a:.4f}" for a in v)
            row[f.name] = v
        if pixel_size_um is not None:
            for name in self._LENGTHS:
                row[f"{name}_um"] = getattr(self, f"{name}_px") * pixel_size_um
        return row


def _edge_width(fit) -> float:
    return max(1.0, fit.rms)


def measure_array(img: np.ndarray, *, file: str = "<array>", page: int = 0,
                  rng: np.random.Generator | None = None) -> list[CapsuleMeasurement]:
    """Measure a grey image (2-D array). Raises MeasurementError when no capsule is found."""
    img = np.asarray(img, np.float32)
    if img.ndim != 2:
        raise MeasurementError(f"{file}: expected a grey image, got shape {img.shape}")
    rng = rng if rng is not None else np.random.default_rng(0)
    # Uniform: the 0.1-99.9 % range of every 4th pixel in both directions is empty (a full-image
    # partition cost ~20 ms of a 2-megapixel image's budget; a capsule is far larger than 4 px).
    lo, hi = np.percentile(img[::4, ::4], [0.1, 99.9])
    span = float(hi - lo)
    if not span > 0:
        raise MeasurementError(f"{file}{_pg(page)}: no capsule found (the image is uniform)")
    fits = {}  # outlines refined while choosing the candidates, reused below
    cands, _, _ = find_candidates(img, fits=fits)
    if not cands:
        raise MeasurementError(f"{file}{_pg(page)}: no capsule found (no round object stands out of the background)")
    H, W = img.shape
    out = []
    for cand in cands:
        others = [o for o in cands if o is not cand]
        fit = refine_outline(img, cand, others, fits=fits)
        if fit is None:
            out.append(CapsuleMeasurement(file, page, "error", "outline fit failed", cand.x, cand.y, cand.r,
                                          near_border=cand.touches_border))
            continue
        edge_sd = 0.5 * _edge_width(fit)  # where on the blurred edge the silhouette is
        r_sd = math.hypot(fit.r_sd, edge_sd)
        near = bool(fit.x - fit.r < 2 or fit.y - fit.r < 2 or fit.x + fit.r > W - 3 or fit.y + fit.r > H - 3)
        base = dict(file=file, page=page, capsule_x_px=fit.x, capsule_y_px=fit.y, capsule_radius_px=fit.r,
                    capsule_radius_sd_px=r_sd, near_border=near, outline_modulation=fit.modulation)
        rim = find_rim(img, fit.x, fit.y, fit.r, rng=rng, edge_px=_edge_width(fit))
        # A depression whose rim lies inside the outline leaves the sphere's round silhouette; corners that
        # push it out (deep polygonal states) put the rim at or beyond the outline band, and the feature
        # found inside is then the dimple's inner wall (solver shells: 0.73 R against a crest at 0.93 R).
        deformed = fit.modulation >= OUTLINE_MODULATION_MAX
        deformed_note = (f"outline not round ({fit.modulation_order}-fold, {100 * fit.modulation:.1f} % of R): the "
                         "depression reaches the silhouette") if deformed else ""
        if not rim.found:
            if deformed and rim.coverage >= 0.75:
                out.append(_creases_or_sphere(img, fit, rim, base, r_sd, f"{deformed_note}; rim not measured",
                                              state="unknown", outline_k=fit.modulation_order))
            elif "not separable" in rim.reason and rim.coverage >= 0.75:
                out.append(_band_rim(img, fit, rng, base, r_sd)
                           or _creases_or_sphere(img, fit, rim, base, r_sd, rim.reason, state="unknown"))
            elif rim.coverage < 0.75 or "too small" in rim.reason:
                out.append(CapsuleMeasurement(**base, state="unknown", error=rim.reason,
                                              rim_clipped_fraction=rim.clipped_fraction))
            else:
                # Face-on, an inverted cap has the sphere's |n_z| everywhere: a depression whose rim lies
                # outside the searched band shades like the sphere and is not excluded by this verdict.
                lo, hi = RIM_SEARCH_LO, rim.search_limit_px / fit.r if rim.search_limit_px > 0 else NAN
                note = (f"no rim between {lo:.2f} R and {hi:.2f} R; a depression with its rim outside that band "
                        f"(opening angle below {math.degrees(math.asin(lo)):.0f} or above {math.degrees(math.asin(min(hi, 1.0))):.0f} deg, "
                        f"dV/V above {dv_over_v_cap(hi, 1.0)[1]:.2f}) shades like a sphere face-on and is not excluded")
                out.append(_band_rim(img, fit, rng, base, r_sd) or _creases_or_sphere(img, fit, rim, base, r_sd, note))
            continue
        if rim.wall_band_px > 0 and np.isfinite(rim.search_limit_px):
            # Only the dimple's inner wall was traced (no crest line): a W-fold crease pattern across the
            # disc, the stricter cue (folds.count_creases), gives W as it did without the trace.
            cc = count_creases(img, fit.x, fit.y, fit.r)
            if cc is not None:
                out.append(_creases_or_sphere(img, fit, rim, base, r_sd, "", cc=cc))
                continue
        m = _with_rim(img, fit, rim, base, r_sd, deformed_note)
        if m.state == "axisymmetric" and rim.clipped_fraction > CLIPPED_MIN:
            # A round rim censored at the search limit may lie beyond it: a polygonal rim in the outline band
            # is then the crest, and the round feature found inside it the dimple's inner wall.
            m = _band_rim(img, fit, rng, base, r_sd, f"round rim at the main search limit on "
                          f"{100 * rim.clipped_fraction:.0f} % of azimuths") or m
        out.append(m)
    return out


def _band_rim(img, fit, rng, base, r_sd, main="no rim in the main search band") -> CapsuleMeasurement | None:
    """A polygonal rim in the outline band (rim.find_band_rim), where the main search found none: W from its
    corners (folds.band_corners), the rim radius the path's mean, censored towards R by the fraction of
    azimuths at the band's outer limit (the corners beyond it); None when no such rim is found. The band's
    null is drawn from a child generator, so the other capsules' nulls are those of the main search. ``main``
    says what the main search found (the note's first part)."""
    rim = find_band_rim(img, fit.x, fit.y, fit.r, rng=rng.spawn(1)[0], edge_px=_edge_width(fit))
    if not rim.found:
        return None
    corners = band_corners(rim, rim.radius_sd_px)  # half a radial bin: the path's location error
    if corners is None or corners.folds < FOLDS_MIN:
        return None
    f = rim.clipped_fraction
    half = 0.5 * f * max(fit.r - rim.search_limit_px, 0.0)
    r_rim, r_rim_sd = rim.radius_px + half, math.hypot(rim.radius_sd_px, half)
    th, dv, dv_sd = dv_over_v_cap(r_rim, fit.r, r_rim_sd, r_sd)
    cx, cy = fit.x, fit.y
    angles = tuple(float(a % (2 * math.pi)) for a in corners.corner_azimuths)
    r_at = np.interp(angles, rim.phi, rim.r_px, period=2 * math.pi) if angles else np.zeros(0)
    tips = _image_points(cx, cy, angles, r_at)
    curve = _image_points(cx, cy, rim.phi[::2], rim.r_px[::2])
    why = (f"{main}; a {corners.folds}-cornered rim in the outline band (mean "
           f"{rim.radius_px / fit.r:.2f} R, at the band's outer limit {rim.search_limit_px / fit.r:.3f} R on "
           f"{100 * f:.0f} % of azimuths): rim radius and dV/V censored towards R")
    return CapsuleMeasurement(**base, state="polygonal", error=why, rim_x_px=cx, rim_y_px=cy, rim_radius_px=r_rim,
                              rim_radius_sd_px=r_rim_sd, rim_angle_rad=th, dv_over_v=dv,
                              dv_over_v_sd=dv_sd if math.isfinite(dv_sd) else UNBOUNDED_DV_SD, folds=corners.folds,
                              folds_sd=corners.folds_sd, folds_confidence=corners.p_polygonal,
                              fold_angles_rad=angles, rim_clipped_fraction=f, rim_curve_px=curve, fold_tips_px=tips)


def _creases_or_sphere(img, fit, rim, base, r_sd, note, state="spherical", cc=None,
                       outline_k=0) -> CapsuleMeasurement:
    """No rim inside the searched band: a W-fold crease pattern across the disc (folds.count_creases, or
    ``cc`` when already counted), else the W-fold pattern band by band (pattern.count_pattern), else a
    k-fold outline (``outline_k`` >= 3), makes it a polygonal depression whose rim was not traced: rim
    radius and dV/V censored to [lo, R], lo the search limit (creases, outline) or the inner edge of the
    annulus inside the outermost one carrying the pattern (the folds end at the rim's corners, and the
    rim's mean radius lies inside its corners); otherwise ``state``
    (spherical, dV/V 0, or unknown) with the note."""
    searched = np.isfinite(rim.search_limit_px)
    if cc is None:
        cc = count_creases(img, fit.x, fit.y, fit.r) if searched else None
    limit = min(rim.search_limit_px, fit.r)
    cue, lo, pattern_to = "the creases", limit, NAN
    if cc is None and searched:
        pc = _fold_pattern(img, fit, rim)
        if pc is not None:
            cc = CreaseCount(pc.folds, pc.folds_sd, pc.confidence, pc.evidence, pc.angles_rad)
            cue, pattern_to = "the fold pattern", pc.outer_r
            lo = min(max(pc.outer_r - 2 * pc.band_width, RIM_SEARCH_LO) * fit.r, lo)
    if cc is None and outline_k >= 3 and searched:
        # An axisymmetric shell keeps a round silhouette: a k-fold outline is the corners' signature (as in
        # _with_rim, with the same sd and confidence).
        cc = CreaseCount(outline_k, OUTLINE_FOLDS_SD, OUTLINE_FOLDS_CONFIDENCE, NAN, ())
        cue = f"the outline's {outline_k}-fold shape"
    if cc is None:
        if state == "spherical":
            return CapsuleMeasurement(**base, state="spherical", rim_angle_rad=0.0, dv_over_v=0.0, folds=0,
                                      folds_sd=NAN, error=note)
        return CapsuleMeasurement(**base, state=state, error=note, rim_clipped_fraction=rim.clipped_fraction)
    r_rim, r_rim_sd = 0.5 * (lo + fit.r), 0.5 * (fit.r - lo)
    th, dv, dv_sd = dv_over_v_cap(r_rim, fit.r, r_rim_sd, r_sd)
    seen = "only the dimple's inner wall traced" if rim.found else "no rim"
    if cue == "the creases":
        sign = f"{cc.folds} radial fold creases across the disc"
    elif cue == "the fold pattern":
        sign = f"a {cc.folds}-fold pattern in azimuth out to {pattern_to:.2f} R"
    else:
        sign = f"the outline is {cc.folds}-fold"
    where = (f"a deep depression with its rim between {lo / fit.r:.2f} R and the outline" if cue != "the fold pattern"
             else f"a depression with its rim not traced, between {lo / fit.r:.2f} R and the outline")
    why = (f"{seen} inside {limit / fit.r:.2f} R, but {sign}: {where}; W from {cue}, "
           "rim radius and dV/V censored to that range")
    if cue not in ("the creases", "the fold pattern"):
        why = f"{note}; {why}"
    cx, cy = fit.x, fit.y
    tips = _image_points(cx, cy, cc.angles_rad, r_rim)
    return CapsuleMeasurement(**base, state="polygonal", error=why, rim_x_px=cx, rim_y_px=cy, rim_radius_px=r_rim,
                              rim_radius_sd_px=r_rim_sd, rim_angle_rad=th, dv_over_v=dv,
                              dv_over_v_sd=dv_sd if math.isfinite(dv_sd) else UNBOUNDED_DV_SD, folds=cc.folds,
                              folds_sd=max(cc.folds_sd, UNTRACED_FOLDS_SD), folds_confidence=cc.confidence,
                              fold_angles_rad=cc.angles_rad, rim_clipped_fraction=rim.clipped_fraction, fold_tips_px=tips)


def _censored_radius(fit, rim, deformed_note):
    """Rim radius, its sd and a note: the measured mean radius, or a censored range (module docs)."""
    r_rim, r_rim_sd, note = rim.radius_px, rim.radius_sd_px, ""
    if rim.wall_band_px > 0:
        # Traced on the dimple's steep inner wall (rim.find_rim): the crest lies outside the trace, by up to
        # about the band's width; report the middle of [trace, trace + band] with the half-width in the sd.
        half = 0.5 * min(rim.wall_band_px, max(fit.r - r_rim, 0.0))
        r_rim, r_rim_sd = r_rim + half, math.hypot(r_rim_sd, half)
        note = ("rim traced on the dimple's inner wall (no crest line stood out): rim radius and dV/V "
                "from [trace, trace + band width]")
    if rim.clipped_fraction > CLIPPED_MIN:
        # Censored rim: on a fraction f of azimuths it sits at the search limit and may really lie
        # anywhere out to the outline, so the mean radius lies in [r0, r0 + f (R - r_limit)]. Report
        # the middle of that range with its half-width added to the sd (never the clipped value alone).
        f = rim.clipped_fraction
        half = 0.5 * f * max(fit.r - rim.search_limit_px, 0.0)
        r_rim, r_rim_sd = rim.radius_px + half, math.hypot(rim.radius_sd_px, half)
        note = (f"rim at the outer search limit ({rim.search_limit_px / fit.r:.2f} R) on {100 * f:.0f} % of "
                "azimuths: rim radius and dV/V censored, their sd spans the possible range")
    if deformed_note:
        # The rim lies somewhere between the feature found and the outline: report the middle of
        # [r0, R] with the half-width in the sd (this range contains the clipped one above).
        half = 0.5 * max(fit.r - rim.radius_px, 0.0)
        r_rim, r_rim_sd = rim.radius_px + half, math.hypot(rim.radius_sd_px, half)
        note = f"{deformed_note}: rim radius and dV/V censored, their sd spans [rim found, R]"
    return r_rim, r_rim_sd, note


def dv_over_v_angle(theta, theta_sd):
    """Inverted-cap dV/V = (1 - cos theta)^2 (2 + cos theta) / 2 and its sd, d(dV/V)/d theta = 1.5 sin^3 theta."""
    c = math.cos(theta)
    return (1 - c) ** 2 * (2 + c) / 2, 1.5 * math.sin(theta) ** 3 * theta_sd


def _image_points(cx, cy, phi, r):
    """Image points (x, y) at polar angles ``phi`` and radii ``r`` about (cx, cy): y grows downwards."""
    phi = np.asarray(phi, float)
    r = np.broadcast_to(np.asarray(r, float), phi.shape)
    return tuple(zip((cx + r * np.cos(phi)).tolist(), (cy - r * np.sin(phi)).tolist()))


def _curve_points(curve, cx, cy, phi):
    return _image_points(cx, cy, phi, curve(phi))


def _with_rim(img, fit, rim, base, r_sd, deformed_note) -> CapsuleMeasurement:
    """The measurement of a capsule whose rim was found: radius, dV/V, tilt, W (docs/image.md)."""
    r_rim, r_rim_sd, note = _censored_radius(fit, rim, deformed_note)
    th, dv, dv_sd = dv_over_v_cap(r_rim, fit.r, r_rim_sd, r_sd)
    rim_x, rim_y = rim.x_px, rim.y_px
    tilt = estimate_tilt(rim, fit.x, fit.y, fit.r, r_sd, math.hypot(fit.x_sd, fit.y_sd))
    fold_rim, ellipse = rim, None
    if tilt is not None and tilt.used and not deformed_note:
        frame = rim_in_frame(rim, tilt, fit.x, fit.y)
        corr = max(1.0, 2.0 * radial_bin(fit.r) / (2 * np.pi * tilt.ellipse.a / len(rim.phi)))
        order = fourier_order(frame)
        curve = fit_fourier(rim.phi, frame, order, corr_len=corr) if order >= 2 else None
        if curve is not None:
            e = ellipse = tilt.ellipse
            fold_rim = replace(rim, r_px=frame, curve=curve)
            rim_x, rim_y = e.cx, e.cy
            dr = radial_bin(fit.r)
            r_rim, r_rim_sd = e.a, math.hypot(e.a_sd, 0.5 * dr)
            th, th_sd = tilt.theta, tilt.theta_sd
            dv, dv_sd = dv_over_v_angle(th, th_sd)
            note = (f"dimple tilted {math.degrees(tilt.tilt_rad):.0f} deg: rim radius, dV/V and W read on the "
                    "rim's ellipse")
    if tilt is not None and tilt.note:
        note = "; ".join(x for x in (note, tilt.note) if x)
    # Rim points are located sub-bin by a parabola: half a radial bin is their location error.
    fc = count_folds(img, fit.x, fit.y, fold_rim, ellipse=ellipse, noise_px=0.5 * radial_bin(fit.r))
    c = fold_rim.curve
    k = np.arange(len(c.coef_cos))
    modulation = float(np.sqrt(np.sum(c.coef_cos[k >= 2] ** 2 + c.coef_sin[k >= 2] ** 2) / 2) / float(c.coef_cos[0]))
    if fc.state == "polygonal":
        # The inverted-cap volume is a model: a polygonal rim adds a model error of the size of its
        # modulation (same derivative as the rim-radius error).
        _, _, dv_mod = dv_over_v_cap(r_rim, fit.r, modulation * r_rim, 0.0)
        dv_sd = math.hypot(dv_sd, dv_mod)
    folds, folds_sd, conf, state, angles = (fc.folds if fc.state == "polygonal" else 0, fc.folds_sd,
                                            fc.confidence, fc.state, fc.angles_rad)
    tips = _tips(fold_rim, ellipse, fit, angles)
    if ellipse is not None:
        angles = tuple(float(math.atan2(-(y - rim_y), x - rim_x) % (2 * math.pi)) for x, y in tips)
    # An axisymmetric shell has a round silhouette face-on: a k-fold outline (k >= 3, >= 1 % of R) is itself
    # the corners' signature (solver shells: k = W on all deep states) when the rim's spectrum failed (the
    # feature found inside such an outline is the dimple's inner wall, whose corners are not the rim's);
    # OUTLINE_FOLDS_SD and OUTLINE_FOLDS_CONFIDENCE say how sure.
    outline_w = bool(deformed_note) and (fc.state != "polygonal" or fc.by_corners) and fit.modulation_order >= 3
    pc = _fold_pattern(img, fit, rim) if fc.state == "polygonal" or outline_w else None
    pattern = _pattern_check(fc, pc)
    if pattern is not None:
        folds, folds_sd, conf, state, angles, why = pattern
        note = "; ".join(x for x in (note, why) if x)
    elif outline_w and pc is not None:
        # The fold pattern, where there is one, is read before the outline (as in _creases_or_sphere): k can
        # be a multiple or divisor of W, or the tilt's own asymmetry.
        folds, folds_sd, conf, state, angles = (pc.folds, max(pc.folds_sd, UNTRACED_FOLDS_SD), pc.confidence,
                                                "polygonal", pc.angles_rad)
        note += (f"; W from a {pc.folds}-fold pattern in azimuth across the disc (rim cues: {fc.state}; "
                 f"outline {fit.modulation_order}-fold)")
    elif outline_w:
        folds, folds_sd, conf, state, angles, tips = (fit.modulation_order, OUTLINE_FOLDS_SD,
                                                       OUTLINE_FOLDS_CONFIDENCE, "polygonal", (), ())
        note += f"; W from the outline's {fit.modulation_order}-fold shape (rim cues: {fc.state})"
    if pattern is not None or (outline_w and pc is not None):
        # The pattern's fold angles, placed on the traced rim.
        tips = _image_points(fit.x, fit.y, angles, rim.curve(np.asarray(angles, float)))
    tcols = {} if tilt is None else dict(tilt_rad=tilt.tilt_rad, tilt_sd_rad=tilt.tilt_sd_rad,
                                         tilt_azimuth_rad=tilt.azimuth_rad, rim_axis_ratio=tilt.axis_ratio,
                                         tilt_used=ellipse is not None)
    return CapsuleMeasurement(
        **base, error=note, rim_x_px=rim_x, rim_y_px=rim_y, rim_radius_px=r_rim,
        rim_radius_sd_px=r_rim_sd, rim_angle_rad=th, dv_over_v=dv, dv_over_v_sd=dv_sd,
        folds=folds, folds_sd=folds_sd, folds_confidence=conf, state=state, fold_angles_rad=angles,
        rim_modulation=modulation, rim_clipped_fraction=rim.clipped_fraction, **tcols,
        rim_curve_px=_curve_points(rim.curve, fit.x, fit.y, np.linspace(0, 2 * np.pi, 361)),
        fold_tips_px=tips)


def _fold_pattern(img, fit, rim):
    """The W-fold pattern across the disc about the capsule centre, out to the rim search's limit
    (pattern.count_pattern), or None."""
    return count_pattern(img, fit.x, fit.y, fit.r, hi=min(rim.search_limit_px / fit.r, PATTERN_HI))


def _pattern_check(fc, pc):
    """The rim's count ``fc`` against the fold pattern's ``pc`` (_fold_pattern, None if there is none): a
    polygonal rim whose count is PATTERN_DISAGREEMENT or more folds from the pattern's takes the pattern's
    (the rim's count is the one an oval, a tilt or a jumpy path confuses: W 3-4 read for rims of 8-12
    corners), with the disagreement in the sd, unless the pattern's W is half the rim's (its sub-harmonic).
    (folds, sd, confidence, state, angles, note) or None when the rim's count stands. A round rim stays
    round: a solver bowl on a 2,562-vertex icosphere carries its mesh's five-fold facet pattern
    (tests/image/test_solver_meshes.py)."""
    if fc.state != "polygonal":
        return None
    if pc is None or abs(pc.folds - fc.folds) < PATTERN_DISAGREEMENT or fc.folds == 2 * pc.folds:
        # (A pattern of half the rim's corners is its sub-harmonic: a W-gon's jittered corners give W/2 some
        # power, and W/2's nested evidence holds W's.)
        return None
    sd = math.sqrt(pc.folds_sd ** 2 + fc.folds_sd ** 2 + (0.5 * (pc.folds - fc.folds)) ** 2)
    return (pc.folds, sd, 0.5 * pc.confidence, "polygonal", pc.angles_rad,
            f"the rim's {fc.folds} corners against a {pc.folds}-fold pattern in azimuth across the disc: W from "
            "the pattern, the disagreement in its sd")


def _tips(fold_rim, ellipse, fit, angles):
    """Fold tips as image points: on the rim curve at each corner angle (frame angles through the ellipse)."""
    if not angles:
        return ()
    a = np.asarray(angles, float)
    r = fold_rim.curve(a)
    if ellipse is None:
        return _image_points(fit.x, fit.y, a, r)
    x, y = ellipse.from_frame(a, r / ellipse.a)
    return tuple(zip(x.tolist(), y.tolist()))


def _pg(page):
    return f" (page {page + 1})" if page else ""


def measure_image(path, *, pixel_size_um: float | None = None, seed: int = 0) -> list[CapsuleMeasurement]:
    """Measure every capsule on every page of an image file (see docs/image.md).

    ``pixel_size_um`` is accepted for symmetry with the CLI; lengths stay in pixels in the dataclass and
    :meth:`CapsuleMeasurement.to_row` adds the micrometre columns. ``seed`` seeds the rim detector's
    null paths (results do not depend on it beyond noise). Raises MeasurementError naming the file and
    the reason for an unreadable or truncated file, a missing path, or a page without any capsule.
    """
    if pixel_size_um is not None and not (pixel_size_um > 0 and math.isfinite(pixel_size_um)):
        raise MeasurementError(f"{path}: pixel size must be a positive number of micrometres, got {pixel_size_um}")
    pages = read_pages(path)
    rng = np.random.default_rng(seed)
    out = []
    for i, img in enumerate(pages):
        out.extend(measure_array(img, file=str(path), page=i, rng=rng))
    return out
