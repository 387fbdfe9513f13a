"""Atomic file output: no file is ever left half-written.

One implementation, the solver's (``shellinfer.solver._io.atomic_write``): the solver imports
nothing from the rest of shellinfer, so the dependency runs this way.
"""

from __future__ import annotations

from pathlib import Path

from .solver._io import atomic_write


def atomic_write_bytes(path, data: bytes) -> Path:
    """Write ``data`` to ``path``: temporary file in the same directory, fsync, os.replace.
    Parent directories are created; the file gets ordinary permissions (0666 & ~umask)."""
    path = Path(path)
    atomic_write(path, data)
    return path
