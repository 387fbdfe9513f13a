"""Forward minimizer (installed as ``shellinfer.solver``): a triangulated spherical shell with
the energy of Quilliet 2012 (eq. (6)), deflated at imposed volume, equilibrium after
equilibrium. Needs numpy, scipy, trimesh and numba (pypardiso optional); no cv2, emcee or
matplotlib.
"""

from ._version import __version__
from .material import Material, PhysicalScale
from .simulate import SimulationResult, simulate

__all__ = ["Material", "PhysicalScale", "SimulationResult", "simulate", "__version__"]
