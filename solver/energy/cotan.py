"""The paper's vertex form of the bending energy, for cross-checking the Koiter energy.

    E = sum_v A_v [ 1/2 kappa (c_v - c0*)^2 + gamma_eff ],
with c_v = 2 H_v from the cotangent Laplacian of the positions (mean-curvature normal
K_v = (1 / 2A_v) sum_j (cot a_ij + cot b_ij)(x_v - x_j) = 2 H_v n_v) and A_v the mixed
Voronoi area of Meyer et al. (2003) (barycentric areas leave a ~15 % curvature error at the
icosphere's five-fold vertices: c/2 = 1.146/R there instead of 1/R, measured by the project;
mixed areas give c = 2/R within 1e-3 everywhere, tests/solver/test_energy.py). Not Surface
Evolver's star_perp_sq_mean_curvature (that one is energy/cotangent.py's perp form: barycentric
areas, c = 6 g . N/|N|^2). Value only: it is not minimised here.
"""

import numpy as np


def mixed_areas_and_curvature(x, faces):
    """(A_v (N,), signed c_v = 2 H_v (N,)) with c > 0 on a sphere with outward faces."""
    n = len(x)
    p = [x[faces[:, i]] for i in range(3)]
    cot = np.empty((len(faces), 3))
    area_f = 0.5 * np.linalg.norm(np.cross(p[1] - p[0], p[2] - p[0]), axis=1)
    for i in range(3):
        a, b = p[(i + 1) % 3] - p[i], p[(i + 2) % 3] - p[i]
        cot[:, i] = np.einsum("ij,ij->i", a, b) / np.linalg.norm(np.cross(a, b), axis=1)
    K = np.zeros((n, 3))
    A = np.zeros(n)
    for i in range(3):
        j, k = (i + 1) % 3, (i + 2) % 3
        # edge (j, k) is opposite vertex i
        w = cot[:, i][:, None] * (p[j] - p[k])
        np.add.at(K, faces[:, j], w)
        np.add.at(K, faces[:, k], -w)
    obtuse = cot < 0
    for i in range(3):
        j, k = (i + 1) % 3, (i + 2) % 3
        ej = np.sum((p[k] - p[i]) ** 2, 1)  # edge opposite j
        ek = np.sum((p[j] - p[i]) ** 2, 1)  # edge opposite k
        vor = (ej * cot[:, j] + ek * cot[:, k]) / 8.0
        any_obt = obtuse.any(1)
        a_i = np.where(any_obt, np.where(obtuse[:, i], area_f / 2, area_f / 4), vor)
        np.add.at(A, faces[:, i], a_i)
    K /= (2.0 * A)[:, None]
    # Sign from the area-weighted vertex normal.
    nrm = np.zeros((n, 3))
    fn = np.cross(p[1] - p[0], p[2] - p[0])
    for i in range(3):
        np.add.at(nrm, faces[:, i], fn)
    c = np.sign(np.einsum("ij,ij->i", K, nrm)) * np.linalg.norm(K, axis=1)
    return A, c


def paper_bending_energy(x, faces, poisson, bending_modulus=1.0):
    """sum_v A_v [1/2 kappa (c_v - c0*)^2 + gamma_eff] with R = 1 (Quilliet 2012, eq. (6))."""
    A, c = mixed_areas_and_curvature(x, faces)
    c0 = 1.0 + poisson
    gamma_eff = 0.5 * (1.0 - poisson**2) * bending_modulus
    return float(np.sum(A * (0.5 * bending_modulus * (c - c0) ** 2 + gamma_eff)))
