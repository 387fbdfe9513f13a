"""Micrograph measurement: capsule outline, depression rim, dV/V and the fold count W.

Public API: :func:`measure_image`, :func:`measure_array`, :class:`CapsuleMeasurement`,
:func:`write_overlay`, :func:`read_pages`. The synthetic renderer used by the tests lives in
:mod:`shellinfer.image.synthetic`. See docs/image.md for the methods and their limits.
"""

from .io import read_pages
from .measure import CapsuleMeasurement, dv_over_v_cap, measure_array, measure_image
from .overlay import write_overlay

__all__ = ["CapsuleMeasurement", "dv_over_v_cap", "measure_array", "measure_image", "read_pages", "write_overlay"]
