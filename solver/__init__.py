"""Forward minimizer (installed as ``shellinfer.solver``): a triangulated spherical shell with
the energy of Quilliet 2012 (eq. (6)), deflated at imposed volume, equilibrium after
equilibrium. Needs numpy, scipy, trimesh (numba, pypardiso optional); no cv2, emcee or
matplotlib.
"""

__version__ = "0.7.2"

from .material import Material, PhysicalScale  # noqa: E402
from .simulate import SimulationResult, simulate  # noqa: E402

__all__ = ["Material", "PhysicalScale", "SimulationResult", "simulate", "__version__"]
