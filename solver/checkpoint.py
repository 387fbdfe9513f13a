"""Checkpoints of a deflation: resume an interrupted run from its last saved equilibrium.

A deflation carries little from one equilibrium to the next (deflate.py): the last two
equilibria (the secant predictor's), the step size, the pending fold probes, the seeded
generator's state, the buckling axis, the dimple hold (its axis and targets), the shift of the
last regularised solve, the work counters and the recorded trajectory. A checkpoint stores all
of it; the tangent predictor's factorisation is rebuilt by one factorisation at the last
equilibrium (``NewtonSolver.refactor``).

What a resumed run is: the same protocol continued from the same state and generator, so its
further equilibria are those of the uninterrupted run to the Newton tolerance, not bitwise (the
uninterrupted run's predictor may use the factorisation one short Newton step behind the
equilibrium, newton.py; the resumed one uses the equilibrium's own). The eigenvector guess of
the saddle escapes is not stored (it only seeds an iterative eigensolver). Every resume is
recorded (``resumes``: step, dV/V and compute time so far), and a checkpoint is refused by a
run whose model, settings (other than ``dv_max``, which may grow) or solver version differ.

File: one ``.npz`` (positions as float64 arrays, everything else as one JSON string), written to
a temporary name and renamed; a file that does not parse is reported, never half-read.
"""

from __future__ import annotations

import io
import json
import zipfile
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from . import __version__
from ._io import atomic_write, json_default

FORMAT = "shellinfer-deflation-checkpoint"
FORMAT_VERSION = 1


class CheckpointError(ValueError):
    """A checkpoint that cannot be used: unreadable, or written for another run."""


@dataclass(frozen=True)
class DeflationCheckpoint:
    fingerprint: dict              # run_fingerprint(): what must match for a resume
    records: tuple                 # EquilibriumRecord, in order
    x_last: np.ndarray             # last equilibrium (n, 3)
    x_prev: np.ndarray | None      # the one before (secant predictor), None after the first
    dvs: tuple                     # their dV/V
    step: float                    # the next step (of V_init)
    k: int                         # index of the last recorded step
    pending_probes: tuple          # fold-probe volumes not reached yet
    rng_state: dict                # numpy Generator bit_generator.state after the last equilibrium
    buckle_axis: np.ndarray        # the seeded axis of Pogorelov's buckling start
    hold: tuple | None             # (axis (3,), targets (2,)) of the dimple hold, or None
    mu_pd: float | None            # last positive-definiteness shift (newton.py)
    predictor: bool                # whether the tangent predictor was available at x_last
    counters: dict                 # NewtonSolver.counters()
    elapsed_seconds: float         # compute time of the run up to this checkpoint
    resumes: tuple = field(default=())  # earlier resumes: ({"step", "dv_over_v", "elapsed_seconds"}, ...)


def run_fingerprint(model, settings) -> dict:
    """What identifies a deflation for resuming: solver version, material, mesh, bending form and
    every setting except ``dv_max`` (a finished run may be continued deeper)."""
    s = asdict(settings)
    s.pop("dv_max", None)
    fp = dict(solver_version=__version__, fvk=float(model.material.fvk), poisson=float(model.material.poisson),
              vertices=int(len(model.geometry.x0)), bending=model.bending_form, settings=s)
    return json.loads(json.dumps(fp, default=json_default))  # tuples -> lists, as read back


def check_fingerprint(checkpoint: DeflationCheckpoint, expected: dict):
    """Raise CheckpointError naming the first difference between a checkpoint and this run."""
    got = checkpoint.fingerprint
    for key in ("solver_version", "fvk", "poisson", "vertices", "bending"):
        if got.get(key) != expected.get(key):
            raise CheckpointError(f"checkpoint is for {key} = {got.get(key)!r}, this run has {expected.get(key)!r}")
    if got.get("settings") != expected.get("settings"):
        a, b = got.get("settings") or {}, expected.get("settings") or {}
        diff = sorted(k for k in set(a) | set(b) if a.get(k) != b.get(k))
        raise CheckpointError(f"checkpoint was written with other settings ({', '.join(diff)})")


def save_checkpoint(path, ckpt: DeflationCheckpoint):
    """Write ``ckpt`` to ``path`` (.npz) atomically."""
    meta = {k: v for k, v in asdict(ckpt).items() if k not in ("x_last", "x_prev", "buckle_axis", "records")}
    meta["records"] = [asdict(r) for r in ckpt.records]
    meta["buckle_axis"] = np.asarray(ckpt.buckle_axis, float).tolist()
    if ckpt.hold is not None:
        meta["hold"] = [np.asarray(a, float).tolist() for a in ckpt.hold]
    meta.update(format=FORMAT, format_version=FORMAT_VERSION)
    arrays = {"x_last": np.asarray(ckpt.x_last, float)}
    if ckpt.x_prev is not None:
        arrays["x_prev"] = np.asarray(ckpt.x_prev, float)
    buf = io.BytesIO()
    np.savez(buf, meta=np.array(json.dumps(meta, default=json_default)), **arrays)
    atomic_write(Path(path), buf.getvalue())


def load_checkpoint(path) -> DeflationCheckpoint:
    """Read a checkpoint written by ``save_checkpoint``; CheckpointError if it is not one."""
    from .deflate import EquilibriumRecord

    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(str(z["meta"]))
            x_last = np.array(z["x_last"])
            x_prev = np.array(z["x_prev"]) if "x_prev" in z.files else None
    except (OSError, ValueError, KeyError, zipfile.BadZipFile, json.JSONDecodeError) as exc:
        raise CheckpointError(f"{path}: not a readable deflation checkpoint ({exc})") from exc
    if meta.get("format") != FORMAT or meta.get("format_version") != FORMAT_VERSION:
        raise CheckpointError(f"{path}: not a deflation checkpoint of format {FORMAT} v{FORMAT_VERSION}")
    try:
        records = tuple(EquilibriumRecord(**r) for r in meta["records"])
        hold = meta["hold"]
        return DeflationCheckpoint(
            fingerprint=meta["fingerprint"], records=records, x_last=x_last, x_prev=x_prev,
            dvs=tuple(meta["dvs"]), step=float(meta["step"]), k=int(meta["k"]),
            pending_probes=tuple(meta["pending_probes"]), rng_state=meta["rng_state"],
            buckle_axis=np.asarray(meta["buckle_axis"], float),
            hold=None if hold is None else (np.asarray(hold[0], float), np.asarray(hold[1], float)),
            mu_pd=meta["mu_pd"], predictor=bool(meta["predictor"]), counters=meta["counters"],
            elapsed_seconds=float(meta["elapsed_seconds"]), resumes=tuple(meta.get("resumes", ())))
    except (KeyError, TypeError, ValueError) as exc:
        raise CheckpointError(f"{path}: incomplete deflation checkpoint ({exc})") from exc
