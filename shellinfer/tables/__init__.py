"""Lookup tables of the forward solver: sweep, store, assemble, load, interpolate, fit the paper's laws.

Public API (see docs/tables.md)::

    from shellinfer.tables import load_table
    table = load_table()                      # the shipped table; TableError if none or corrupt
    out = table.interpolate(d_over_r, poisson, dv_over_v)   # dict of arrays, NaN + in_range=False outside
    table.coverage, table.version

Building: :class:`GridSpec` -> :meth:`GridSpec.runs` -> :func:`shellinfer.sweep.run_sweep` into a
:class:`RunStore` -> :func:`assemble` -> ``lookup_tables/<name>.*``.
"""

from ..errors import TableError
from .assemble import assemble
from .grid import (GridSpec, RunSpec, d_over_r_from_fvk, edge_over_sqrt_dr, fvk_from_d_over_r, mesh_edge_over_r,
                   mesh_for)
from .store import RunOutput, RunStore
from .table import OUTPUT_KEYS, Table, check_query, load_table, shipped_tables_dir

__all__ = [
    "GridSpec", "OUTPUT_KEYS", "RunOutput", "RunSpec", "RunStore", "Table", "TableError", "assemble", "check_query",
    "d_over_r_from_fvk", "edge_over_sqrt_dr", "fvk_from_d_over_r", "load_table", "mesh_edge_over_r", "mesh_for",
    "shipped_tables_dir",
]
