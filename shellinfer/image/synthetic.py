"""Synthetic micrographs of deflated capsules, for tests and benchmarks (no real data is shipped).

Two parts:

* :func:`capsule_mesh` builds a closed triangulated unit sphere carrying one depression. Its axis is +z
  (towards the viewer). The depression is the inverted spherical cap of opening angle theta (the
  mirror image of the cap through its base plane z = cos theta, the isometric shape of an inverted
  cap, Quilliet 2012 sec. 3), with its rim rounded over a width ``rim_width`` (a real shell's rim is
  smooth over ~sqrt(d R)). For a polygonal state the rim radius is modulated,
  r(phi) = sin(theta) (1 + a m(phi)), m a W-periodic profile with W maxima (the s-cone corners, sharpened by
  ``corner_sharpness``), the base plane height follows the modulation smoothly towards the centre, and
  W fold ridges run inwards from the corners.
* :func:`rasterize` renders any triangulated surface (vertices, faces: a procedural mesh or one exported
  by the solver) seen along -z with a z-buffer and interpolated vertex normals; :func:`shade` turns the
  normal map into intensities under several imaging models, and :func:`acquire` adds what a camera adds
  (illumination, blur, gain, offset, noise, quantisation to 8 or 16 bit).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class CapsuleShape:
    """Geometry of a procedural deflated capsule on the unit sphere (lengths in units of R).

    rim_angle: opening half-angle theta of the depression (rad); 0 means a spherical capsule.
    folds: number of s-cones W (0: axisymmetric rim). amplitude: relative rim modulation a.
    """

    rim_angle: float = 0.0
    folds: int = 0
    amplitude: float = 0.0
    corner_sharpness: float = 1.0
    fold_depth: float = 0.0
    fold_width: float = 0.03
    rim_width: float = 0.01
    orientation: float = 0.0

    @property
    def state(self) -> str:
        if self.rim_angle <= 0:
            return "spherical"
        return "polygonal" if self.folds >= 2 and self.amplitude > 0 else "axisymmetric"

    def modulation(self, phi):
        """Zero-mean W-periodic profile with maxima 1 at the corners phi_k = orientation + 2 pi k / W."""
        phi = np.asarray(phi, float)
        if self.state != "polygonal":
            return np.zeros_like(phi)
        c = (1.0 + np.cos(self.folds * (phi - self.orientation))) / 2.0
        m = c ** self.corner_sharpness
        ref = (1.0 + np.cos(self.folds * np.linspace(0, 2 * np.pi, 2048, endpoint=False))) / 2.0
        mean = np.mean(ref ** self.corner_sharpness)
        return (m - mean) / (1.0 - mean)

    def rim_radius(self, phi):
        """Projected rim radius r(phi) = sin(theta) (1 + a m(phi)) in units of R."""
        return np.sin(self.rim_angle) * (1.0 + self.amplitude * self.modulation(phi))

    def mean_rim_radius(self) -> float:
        return float(np.mean(self.rim_radius(np.linspace(0, 2 * np.pi, 4096, endpoint=False))))

    def corner_angles(self) -> np.ndarray:
        if self.state != "polygonal":
            return np.zeros(0)
        return np.mod(self.orientation + 2 * np.pi * np.arange(self.folds) / self.folds, 2 * np.pi)


def _height(shape: CapsuleShape, alpha, phi):
    """Height z of the deformed surface above the projected point (sin alpha cos phi, sin alpha sin phi)."""
    z = np.cos(alpha)
    if shape.rim_angle <= 0:
        return z
    sin_rim = np.clip(shape.rim_radius(phi), 1e-6, 0.999)
    th = np.arcsin(sin_rim)
    s = np.clip(alpha / th, 0.0, 1.0)
    # Base-plane height: cos(theta(phi)) at the rim, relaxing to the mean plane at the centre so that
    # the surface stays single-valued there.
    h0 = np.cos(shape.rim_angle)
    h = h0 + (np.cos(th) - h0) * s ** 2
    # min(cos alpha, 2h - cos alpha), rounded over rim_width: the sphere outside, its mirror inside.
    upper = alpha < np.pi / 2
    zz = h - np.sqrt((z - h) ** 2 + shape.rim_width ** 2)
    if shape.state == "polygonal" and shape.fold_depth != 0.0:
        # Fold ridges from each corner inwards: a Gaussian crest across the fold, strongest part-way in,
        # vanishing at the centre and at the rim (where the s-cone apex sits).
        dphi = np.angle(np.exp(1j * shape.folds * (phi - shape.orientation))) / shape.folds
        across = np.sin(alpha) * dphi
        along = s * np.sqrt(np.clip(1.0 - s, 0.0, 1.0)) * 2.6
        zz = zz + shape.fold_depth * np.sin(shape.rim_angle) * along * np.exp(-(across / shape.fold_width) ** 2)
    return np.where(upper, zz, z)


def capsule_mesh(shape: CapsuleShape, n_rings: int = 200, n_segments: int | None = None):
    """Closed, outward-oriented triangulated capsule (vertices (N, 3), faces (M, 3)), radius 1.

    Rings are uniform in the polar angle alpha from the dimple axis, so a silhouette and a rim are both
    sampled at about pi / n_rings.
    """
    n_segments = n_segments or 2 * n_rings
    alpha = np.linspace(0.0, np.pi, n_rings + 1)[1:-1]
    phi = np.linspace(0.0, 2 * np.pi, n_segments, endpoint=False)
    A, P = np.meshgrid(alpha, phi, indexing="ij")
    z = _height(shape, A, P)
    rho = np.sin(A)
    ring = np.stack([rho * np.cos(P), rho * np.sin(P), z], axis=-1).reshape(-1, 3)
    top = np.array([[0.0, 0.0, _height(shape, np.array(0.0), np.array(0.0))]])
    bottom = np.array([[0.0, 0.0, -1.0]])
    verts = np.concatenate([top, ring, bottom])
    nr, ns = len(alpha), n_segments
    idx = 1 + np.arange(nr * ns).reshape(nr, ns)
    nxt = np.roll(idx, -1, axis=1)
    faces = [np.stack([np.zeros(ns, int), idx[0], nxt[0]], 1)]
    a, b, c, d = idx[:-1], nxt[:-1], idx[1:], nxt[1:]
    faces.append(np.stack([a, c, b], -1).reshape(-1, 3))
    faces.append(np.stack([b, c, d], -1).reshape(-1, 3))
    last = len(verts) - 1
    faces.append(np.stack([idx[-1], np.full(ns, last), nxt[-1]], 1))
    return verts, np.concatenate(faces).astype(np.int64)


def vertex_normals(vertices, faces):
    """Area-weighted vertex normals (unit)."""
    tri = vertices[faces]
    fn = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    vn = np.zeros_like(vertices)
    for k in range(3):
        np.add.at(vn, faces[:, k], fn)
    norm = np.linalg.norm(vn, axis=1, keepdims=True)
    return vn / np.where(norm > 0, norm, 1.0)


def place(vertices, centre_xy, radius_px, tilt=0.0, spin=0.0):
    """Unit-sphere mesh -> pixel coordinates (x right, y down, z towards the viewer).

    ``tilt`` rotates the dimple axis away from the line of sight (about the image x axis), ``spin``
    rotates about the line of sight.
    """
    v = np.asarray(vertices, float)
    ct, st = np.cos(tilt), np.sin(tilt)
    x, y, z = v[:, 0], ct * v[:, 1] - st * v[:, 2], st * v[:, 1] + ct * v[:, 2]
    cs, ss = np.cos(spin), np.sin(spin)
    x, y = cs * x - ss * y, ss * x + cs * y
    v = np.stack([x, y, z], 1)
    # Image rows grow downwards: y_px = cy - y keeps a right-handed view from +z.
    return np.stack([centre_xy[0] + radius_px * v[:, 0], centre_xy[1] - radius_px * v[:, 1], radius_px * v[:, 2]], 1)


@dataclass(frozen=True)
class NormalMap:
    """Per-pixel unit normals towards the viewer (nz >= 0) and coverage; zeros where nothing is hit."""

    normal: np.ndarray  # (H, W, 3)
    mask: np.ndarray  # (H, W) bool
    depth: np.ndarray  # (H, W), -inf where empty


def rasterize(meshes, shape_hw, supersample: int = 1, cull_backfaces: bool = True) -> NormalMap:
    """Z-buffer rendering of triangulated surfaces given in pixel coordinates, seen from +z.

    meshes: iterable of (vertices_px (N, 3), faces (M, 3)). Normals are interpolated from area-weighted
    vertex normals with barycentric weights (smooth shading). Rendered at ``supersample`` x the
    resolution; :func:`shade` works on that grid and :func:`downsample` averages back.
    """
    H, W = shape_hw[0] * supersample, shape_hw[1] * supersample
    pix_all, z_all, n_all = [], [], []
    for verts, faces in meshes:
        v = (np.asarray(verts, float) + [0.5, 0.5, 0.0]) * supersample - [0.5, 0.5, 0.0]
        vn = vertex_normals(np.asarray(verts, float) * [1, -1, 1], faces) * [1, -1, 1]
        tri = v[faces]
        e1, e2 = tri[:, 1, :2] - tri[:, 0, :2], tri[:, 2, :2] - tri[:, 0, :2]
        area = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
        lo = np.floor(tri[:, :, :2].min(1)).astype(int)
        hi = np.ceil(tri[:, :, :2].max(1)).astype(int)
        # Back faces (outward normal away from the viewer; y is flipped so the sign is area < 0) are
        # hidden on a closed outward-oriented mesh; culling them halves the work.
        front = area < 0 if cull_backfaces else np.ones(len(area), bool)
        ok = front & (np.abs(area) > 1e-12) & (hi[:, 0] >= 0) & (hi[:, 1] >= 0) & (lo[:, 0] < W) & (lo[:, 1] < H)
        ext = (hi - lo).max(1) + 1
        size = 1
        while ok.any():
            sel = np.nonzero(ok & (ext <= size))[0]
            ok[sel] = False
            if len(sel):
                oy, ox = np.divmod(np.arange(size * size), size)
                px = lo[sel, 0, None] + ox
                py = lo[sel, 1, None] + oy
                t = tri[sel]
                dx, dy = px - t[:, 0, 0, None], py - t[:, 0, 1, None]
                a = area[sel, None]
                b1 = (dx * e2[sel, 1, None] - dy * e2[sel, 0, None]) / a
                b2 = (e1[sel, 0, None] * dy - e1[sel, 1, None] * dx) / a
                b0 = 1.0 - b1 - b2
                inside = (b0 >= -1e-9) & (b1 >= -1e-9) & (b2 >= -1e-9) & (px >= 0) & (py >= 0) & (px < W) & (py < H)
                ti, k = np.nonzero(inside)
                b = np.stack([b0[ti, k], b1[ti, k], b2[ti, k]], 1)
                f = faces[sel[ti]]
                z_all.append(np.einsum("ij,ij->i", b, t[ti, :, 2]))
                n_all.append(np.einsum("ij,ijk->ik", b, vn[f]))
                pix_all.append(py[ti, k] * W + px[ti, k])
            size *= 2
    normal = np.zeros((H * W, 3))
    depth = np.full(H * W, -np.inf)
    if pix_all:
        pix, z, n = np.concatenate(pix_all), np.concatenate(z_all), np.concatenate(n_all)
        order = np.lexsort((-z, pix))
        first = np.ones(len(order), bool)
        first[1:] = pix[order[1:]] != pix[order[:-1]]
        keep = order[first]
        nn = n[keep] / np.linalg.norm(n[keep], axis=1, keepdims=True)
        nn[nn[:, 2] < 0] *= -1.0
        normal[pix[keep]] = nn
        depth[pix[keep]] = z[keep]
    return NormalMap(normal.reshape(H, W, 3), np.isfinite(depth).reshape(H, W), depth.reshape(H, W))


SHADINGS = ("lambert", "specular", "brightfield", "fluorescence")


def shade(nmap: NormalMap, model: str = "lambert", *, light=(0.0, 0.0, 1.0), background: float | None = None,
          contrast: float = 1.0, shininess: float = 30.0, specular: float = 0.6, slope_k: float = 1.5,
          membrane_cap: float = 6.0) -> np.ndarray:
    """Linear intensity (about 0..1) from a normal map.

    lambert: I = max(0, n.l) (matte shell, reflected light); specular: Blinn-Phong, lambert +
    k_s (n.h)^s; brightfield: transmitted light lost at steep slopes, I = bg exp(-k tan^2(slope)) (dark
    steep edges on a bright background); fluorescence: emission proportional to the membrane path
    length 1/n_z (bright edges, capped, on a dark background).
    """
    n, m = nmap.normal, nmap.mask
    nz = np.clip(n[..., 2], 1e-3, 1.0)
    if model in ("lambert", "specular"):
        l = np.asarray(light, float)
        l = l / np.linalg.norm(l)
        val = np.clip(n @ l, 0.0, None)
        if model == "specular":
            hv = l + [0.0, 0.0, 1.0]
            hv = hv / np.linalg.norm(hv)
            val = 0.7 * val + specular * np.clip(n @ hv, 0.0, None) ** shininess
        bg = 0.05 if background is None else background
    elif model == "brightfield":
        tan2 = (1.0 - nz ** 2) / nz ** 2
        bg = 0.9 if background is None else background
        val = bg * (0.85 * np.exp(-slope_k * tan2))
    elif model == "fluorescence":
        val = np.minimum(1.0 / nz, membrane_cap) / membrane_cap
        bg = 0.03 if background is None else background
        val = val + bg
    else:
        raise ValueError(f"unknown shading {model!r}; one of {SHADINGS}")
    return np.where(m, bg + contrast * (val - bg), bg)


def downsample(img: np.ndarray, factor: int) -> np.ndarray:
    if factor == 1:
        return img
    H, W = img.shape[0] // factor, img.shape[1] // factor
    return img[:H * factor, :W * factor].reshape(H, factor, W, factor).mean(axis=(1, 3))


@dataclass(frozen=True)
class Camera:
    """What the microscope and camera add. blur_px: Gaussian PSF sigma; vignetting: relative intensity
    loss at the corners; gradient: relative illumination ramp across the field (direction ``gradient_angle``);
    photons: expected photo-electrons at intensity 1 (Poisson noise); read_noise: Gaussian, in units of
    intensity 1; gain/offset map intensity to the digital range fraction; bits: 8 or 16; invert: swap
    dark and bright."""

    blur_px: float = 1.0
    vignetting: float = 0.0
    gradient: float = 0.0
    gradient_angle: float = 0.0
    photons: float | None = 2000.0
    read_noise: float = 0.005
    gain: float = 0.8
    offset: float = 0.05
    bits: int = 8
    invert: bool = False


def acquire(intensity: np.ndarray, camera: Camera, rng: np.random.Generator) -> np.ndarray:
    """Linear intensity -> integer camera image (uint8 or uint16)."""
    import cv2

    img = np.asarray(intensity, np.float64)
    H, W = img.shape
    yy, xx = np.mgrid[0:H, 0:W]
    u = (xx - (W - 1) / 2) / (W / 2)
    v = (yy - (H - 1) / 2) / (H / 2)
    illum = (1.0 - camera.vignetting * (u ** 2 + v ** 2) / 2.0)
    illum = illum * (1.0 + camera.gradient * (np.cos(camera.gradient_angle) * u + np.sin(camera.gradient_angle) * v) / 2)
    img = img * illum
    if camera.blur_px > 0:
        img = cv2.GaussianBlur(img, (0, 0), camera.blur_px)
    if camera.photons:
        img = rng.poisson(np.clip(img, 0, None) * camera.photons) / camera.photons
    img = img + rng.normal(0.0, camera.read_noise, img.shape)
    if camera.invert:
        img = 1.0 - img
    full = 255 if camera.bits == 8 else 65535
    out = np.clip(np.round((camera.offset + camera.gain * img) * full), 0, full)
    return out.astype(np.uint8 if camera.bits == 8 else np.uint16)


@dataclass(frozen=True)
class CapsuleTruth:
    """What a synthetic capsule really is, in pixels of the final image."""

    x_px: float
    y_px: float
    radius_px: float
    rim_radius_px: float
    folds: int
    state: str
    corner_angles_rad: tuple = field(default=())


def render_field(capsules, shape_hw, *, shading="lambert", camera: Camera = Camera(),
                 rng: np.random.Generator, supersample: int = 1, shade_kw=None, px_per_edge: float = 1.5):
    """Render several capsules [(CapsuleShape, (x, y), radius_px)] into one camera image.

    Returns (image, [CapsuleTruth, ...]). Corner angles are counter-clockwise from the image +x axis
    with the image y axis pointing up (the measurement uses the same convention).
    """
    meshes, truths = [], []
    for shp, (x, y), r in capsules:
        n_rings = int(np.clip(np.pi * r * supersample / px_per_edge, 48, 1600))
        v, f = capsule_mesh(shp, n_rings=n_rings)
        meshes.append((place(v, (x, y), r), f))
        truths.append(CapsuleTruth(x, y, r, r * shp.mean_rim_radius(), shp.folds if shp.state == "polygonal" else 0,
                                   shp.state, tuple(shp.corner_angles())))
    nmap = rasterize(meshes, shape_hw, supersample)
    inten = downsample(shade(nmap, shading, **(shade_kw or {})), supersample)
    return acquire(inten, camera, rng), truths
