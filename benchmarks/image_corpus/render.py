"""Ray-cast micrographs of shells (own image formation; shares nothing with shellinfer.image).

Orthographic camera looking along -z; one ray per sub-pixel through every capsule's window, all hits
kept (trimesh's ray intersector: embree when `embreex` is installed, else the pure-numpy one, which needs
`rtree`). Per sub-pixel the caster returns: coverage, the first hit's point and interpolated normal, the
wall path summed over hits (t / |n_z| per crossing, capped at the grazing chord sqrt(2 t R)), and the
length inside the shell (between entry and exit pairs). The imaging modes combine those:

- reflected: dark background; ambient + Lambert + Blinn-Phong from a light direction L, with cast shadows
  (a second ray from the first hit towards L): the dimple's far side is shadowed.
- brightfield: I0 exp(-mu * wall path - alpha * inside length) (absorption only, no refraction).
- fluorescence: background + k * wall path (projected wall density), then a defocus disk and a Gaussian.
- phase: optical path phi = wall path + beta * inside length; I = I0 (1 - k (phi - G_s * phi)): a dark
  object with the bright halo of Zernike phase contrast.
Then, on the whole frame: illumination ramp and vignetting, optical blur, Poisson and Gaussian noise,
quantisation to 8 or 16 bit, optional JPEG (8 bit).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import trimesh

MODES = ("reflected", "brightfield", "fluorescence", "phase")


def intersector(mesh):
    """trimesh's embree intersector when available, else its pure-numpy one."""
    try:
        from trimesh.ray.ray_pyembree import RayMeshIntersector

        return RayMeshIntersector(mesh), "embree"
    except ImportError:
        from trimesh.ray.ray_triangle import RayMeshIntersector

        return RayMeshIntersector(mesh), "numpy"


@dataclass(frozen=True)
class Placement:
    """Where a shape lands: centre (px, x right, y down), sphere radius (px), orientation."""

    cx: float
    cy: float
    radius_px: float
    rotation: np.ndarray  # 3x3, applied to the shape's vertices (axis +z before)


@dataclass(frozen=True)
class Layers:
    """Sub-pixel-averaged quantities in a capsule's window [y0:y0+h, x0:x0+w]."""

    y0: int
    x0: int
    coverage: np.ndarray
    wall: np.ndarray  # summed wall path, in units of the wall thickness t (1 at normal incidence)
    inside: np.ndarray  # length inside the shell, in R
    shade: np.ndarray | None  # reflected intensity (0 where no hit)


def cast_capsule(shape, place: Placement, frame_hw, wall_t, light=None, ss=2):
    """Ray-cast one shape into its window of the frame; light (unit 3-vector, towards the light) adds the
    reflected shading with shadows. wall_t: wall thickness in R (sets the grazing cap of the wall path)."""
    v = np.asarray(shape.vertices, float) @ place.rotation.T
    mesh = trimesh.Trimesh(v, shape.faces, process=False)
    caster, _ = intersector(mesh)
    extent = np.abs(v[:, :2]).max() * place.radius_px + 2
    h_img, w_img = frame_hw
    x0, x1 = int(max(0, np.floor(place.cx - extent))), int(min(w_img, np.ceil(place.cx + extent)))
    y0, y1 = int(max(0, np.floor(place.cy - extent))), int(min(h_img, np.ceil(place.cy + extent)))
    sub = (np.arange(ss) + 0.5) / ss
    xs = (np.arange(x0, x1)[:, None] + sub[None, :]).ravel()
    ys = (np.arange(y0, y1)[:, None] + sub[None, :]).ravel()
    gx, gy = np.meshgrid((xs - place.cx) / place.radius_px, (place.cy - ys) / place.radius_px)
    inside_disk = gx ** 2 + gy ** 2 < (extent / place.radius_px) ** 2
    ox, oy = gx[inside_disk], gy[inside_disk]
    n_rays = len(ox)
    origins = np.column_stack([ox, oy, np.full(n_rays, 3.0)])
    dirs = np.tile([0.0, 0.0, -1.0], (n_rays, 1))
    tri, ray, loc = caster.intersects_id(origins, dirs, multiple_hits=True, return_locations=True)
    normals = _interpolated_normals(mesh, tri, loc)
    cos = np.abs(normals[:, 2])
    cap = np.sqrt(wall_t / 2)
    wall = np.bincount(ray, 1 / np.maximum(cos, cap), minlength=n_rays)
    hits = np.bincount(ray, minlength=n_rays)
    inside = _inside_length(ray, loc[:, 2], n_rays)
    shade = None
    if light is not None:
        shade = _reflected(caster, ray, loc, normals, n_rays, light)
    shp = gx.shape
    return Layers(y0, x0, *(_downsample(_scatter(a, inside_disk, shp), ss) for a in
                            (hits > 0, wall, inside)),
                  None if shade is None else _downsample(_scatter(shade, inside_disk, shp), ss))


def _scatter(values, mask, shape):
    out = np.zeros(shape)
    out[mask] = values
    return out


def _downsample(a, ss):
    h, w = a.shape[0] // ss, a.shape[1] // ss
    return a[: h * ss, : w * ss].reshape(h, ss, w, ss).mean(axis=(1, 3))


def _interpolated_normals(mesh, tri, loc):
    """Vertex normals interpolated barycentrically at the hits (Phong), unit length."""
    bary = trimesh.triangles.points_to_barycentric(mesh.triangles[tri], loc)
    vn = mesh.vertex_normals[mesh.faces[tri]]
    n = np.einsum("ij,ijk->ik", bary, vn)
    return n / np.linalg.norm(n, axis=1, keepdims=True)


def _inside_length(ray, z, n_rays):
    """Sum over each ray of z_entry - z_exit for consecutive (entry, exit) hit pairs, sorted by depth;
    rays with an odd hit count (a grazing edge hit twice or missed) get 0."""
    order = np.lexsort((-z, ray))
    r, zz = ray[order], z[order]
    counts = np.bincount(r, minlength=n_rays)
    start = np.concatenate([[0], np.cumsum(counts)[:-1]])
    rank = np.arange(len(r)) - start[r]
    sign = np.where(rank % 2 == 0, 1.0, -1.0)
    out = np.bincount(r, sign * zz, minlength=n_rays)
    out[counts % 2 == 1] = 0.0
    return out


def _reflected(caster, ray, loc, normals, n_rays, light, ambient=0.08, kd=0.75, ks=0.35, shine=30):
    """Ambient + Lambert + Blinn-Phong at each ray's first hit, shadowed where a ray to the light is
    blocked; view direction +z."""
    order = np.lexsort((-loc[:, 2], ray))
    first = order[np.r_[True, ray[order][1:] != ray[order][:-1]]]
    p, n = loc[first], normals[first]
    n = n * np.sign(n[:, 2:3] + 1e-12)  # facing the viewer
    lam = np.clip(n @ light, 0, None)
    half = light + np.array([0, 0, 1.0])
    half /= np.linalg.norm(half)
    spec = np.clip(n @ half, 0, None) ** shine
    lit = lam > 0
    blocked = np.zeros(len(first), bool)
    if lit.any():
        o = p[lit] + 1e-4 * n[lit] + 2e-3 * light
        blocked[lit] = caster.intersects_any(o, np.tile(light, (lit.sum(), 1)))
    val = ambient + (kd * lam + ks * spec) * ~blocked
    out = np.zeros(n_rays)
    out[ray[first]] = val
    return out


# ---------------------------------------------------------------- frame formation


@dataclass(frozen=True)
class Imaging:
    """One image's formation settings (all drawn by the corpus generator and recorded)."""

    mode: str
    background: float
    gain: float  # mode strength: reflected albedo scale, mu t, fluorescence k, phase k
    inside: float  # interior absorption / phase per R
    halo_sigma_px: float  # phase contrast halo width
    defocus_px: float  # fluorescence defocus disk radius
    blur_px: float
    vignetting: float
    ramp: float
    photons: float  # photons at full scale (Poisson)
    read_noise: float  # Gaussian sd, full scale 1
    bits: int
    jpeg_quality: int  # 0: none
    invert: bool = False  # reflected on a bright background (dark-field off)


def compose(frame_hw, layers, img: Imaging, rng):
    """The noiseless frame (floats, full scale ~1) from every capsule's layers."""
    h, w = frame_hw
    cov = np.zeros((h, w))
    wall = np.zeros((h, w))
    inside = np.zeros((h, w))
    shade = np.zeros((h, w))
    for lay in layers:
        sl = (slice(lay.y0, lay.y0 + lay.coverage.shape[0]), slice(lay.x0, lay.x0 + lay.coverage.shape[1]))
        cov[sl] = np.maximum(cov[sl], lay.coverage)
        wall[sl] += lay.wall
        inside[sl] += lay.inside
        if lay.shade is not None:
            shade[sl] += lay.shade
    if img.mode == "reflected":
        return img.background * (1 - cov) + img.gain * shade
    if img.mode == "brightfield":
        return img.background * np.exp(-img.gain * wall - img.inside * inside)
    if img.mode == "fluorescence":
        return _defocus(img.background + img.gain * wall, img.defocus_px)
    if img.mode == "phase":
        phi = wall + img.inside * inside
        s = img.halo_sigma_px
        low = cv2.GaussianBlur(phi, (0, 0), s) if s > 0 else phi
        return img.background * (1 - img.gain * (phi - low))
    raise ValueError(f"unknown mode {img.mode}")


def _defocus(a, radius):
    if radius <= 0.5:
        return a
    r = int(np.ceil(radius))
    yy, xx = np.mgrid[-r: r + 1, -r: r + 1]
    k = (xx ** 2 + yy ** 2 <= radius ** 2).astype(float)
    return cv2.filter2D(a, -1, k / k.sum(), borderType=cv2.BORDER_REFLECT)


def finish(frame, img: Imaging, rng):
    """Illumination, optics and sensor: ramp, vignetting, blur, noise, quantisation. Returns uint8/uint16."""
    h, w = frame.shape
    yy, xx = np.mgrid[0:h, 0:w]
    cx, cy = w * rng.uniform(0.3, 0.7), h * rng.uniform(0.3, 0.7)
    r2 = ((xx - cx) ** 2 + (yy - cy) ** 2) / (0.25 * (h * h + w * w))
    ang = rng.uniform(0, 2 * np.pi)
    ramp = 1 + img.ramp * ((xx - w / 2) * np.cos(ang) + (yy - h / 2) * np.sin(ang)) / max(h, w)
    a = frame * ramp * (1 - img.vignetting * r2)
    if img.blur_px > 0:
        a = cv2.GaussianBlur(a, (0, 0), img.blur_px)
    a = np.clip(a, 0, None)
    a = rng.poisson(a * img.photons) / img.photons + rng.normal(0, img.read_noise, a.shape)
    top = 255 if img.bits == 8 else 65535
    scale = 0.9 * top / max(np.percentile(a, 99.9), 1e-6)
    out = np.clip(np.round(a * scale), 0, top)
    return out.astype(np.uint8 if img.bits == 8 else np.uint16)


def write(path, image, jpeg_quality=0):
    """PNG (8/16 bit) or JPEG (8 bit, quality q) by OpenCV; returns the path written."""
    if jpeg_quality:
        path = str(path).rsplit(".", 1)[0] + ".jpg"
        cv2.imwrite(path, image, [cv2.IMWRITE_JPEG_QUALITY, int(jpeg_quality)])
    else:
        path = str(path).rsplit(".", 1)[0] + ".png"
        cv2.imwrite(path, image)
    return path
