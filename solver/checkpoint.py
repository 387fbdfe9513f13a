"""Checkpoints of a deflation: resume an interrupted run from its last saved equilibrium.

A deflation carries little from one equilibrium to the next (deflate.py): the last two
equilibria (the secant predictor's), the step size, the pending fold probes, the seeded
generator's state, the buckling axis, the dimple hold (its axis and targets), the shift of the
last regularised solve, the saddle escapes' eigenvector guess, the work counters and the recorded
trajectory: the loop's state (state.DeflationState). A checkpoint is that value with the run's
fingerprint beside it, and stores all of it; the tangent predictor's factorisation is rebuilt by one
factorisation of the same matrix, at the point where the interrupted run had made it
(``newton.refactor``; the equilibrium itself, or the iterate one short Newton step behind it
when the gradient-first check accepted the equilibrium, newton.py).

What a resumed run is: the same protocol continued from the same state and generator (the
eigenvector guess matters for that: the eigensolver draws fewer random numbers when it has one),
so its further equilibria are those of the uninterrupted run to round-off of the refactorisation
(a fresh sparse analysis), not guaranteed bitwise. Every resume is recorded (``resumes``: step,
dV/V and compute time so far), and a checkpoint is refused by a run whose solver version,
material, mesh (vertex count and a hash of the rest positions and faces), bending form, linear
solver or settings differ (``dv_max`` may grow: a finished run continued deeper, never shrink).
A run that refines its mesh (deflate.refine_mesh) is fingerprinted by its initial mesh and its
refinement settings; its state carries the refined rest mesh (vertices, labelled faces,
generations), which the resume rebuilds and checks to refine the initial one.

File: one ``.npz`` (positions as float64 arrays, everything else as one JSON string), written to
a temporary name and renamed; a file that does not parse is reported, never half-read.
"""

from __future__ import annotations

import hashlib
import io
import json
import zipfile
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from ._version import __version__
from ._io import atomic_write, json_default
from .mesh import reference_from_mesh
from .newton import Continuation, DimpleHold, Predictor
from .refine import AdaptiveMesh
from .records import EquilibriumRecord
from .state import DeflationState

FORMAT = "shellinfer-deflation-checkpoint"
FORMAT_VERSION = 1


class CheckpointError(ValueError):
    """A checkpoint that cannot be used: unreadable, or written for another run."""


@dataclass(frozen=True)
class DeflationCheckpoint:
    """A deflation's state (state.DeflationState) with the fingerprint of the run it belongs to.
    Its attributes read through to the state's (``c.records``, ``c.dvs``, ``c.hold`` ...), the
    names a checkpoint had before the state was one value."""

    fingerprint: dict              # run_fingerprint(): what must match for a resume
    state: DeflationState

    def __getattr__(self, name):
        # Only for names the dataclass itself lacks; "state" guards unpickling/copy before init.
        if name == "state":
            raise AttributeError(name)
        return getattr(self.state, name)


def run_fingerprint(model, settings) -> dict:
    """What identifies a deflation for resuming: solver version, material, mesh (vertex count and
    sha256 of the rest positions and faces: another trimesh could order an icosphere otherwise),
    bending form, the linear solver actually used (``auto`` is PARDISO on one machine and SuperLU
    on another, which reads stability differently) and every setting except ``dv_max`` and ``stop_when_folded`` (where to stop)."""
    from .linalg import backend_name

    s = asdict(settings)
    s.pop("dv_max", None)
    s.pop("stop_when_folded", None)  # where to stop, like dv_max: the trajectory up to there is the same
    g = model.geometry
    mesh = hashlib.sha256(np.ascontiguousarray(g.x0, dtype=np.float64).tobytes()
                          + np.ascontiguousarray(g.faces, dtype=np.int64).tobytes()).hexdigest()
    fp = dict(solver_version=__version__, fvk=float(model.material.fvk), poisson=float(model.material.poisson),
              vertices=int(len(g.x0)), mesh_sha256=mesh, bending=model.bending_form,
              linear_solver=backend_name(settings.newton.backend), settings=s)
    return json.loads(json.dumps(fp, default=json_default))  # tuples -> lists, as read back


def check_fingerprint(checkpoint: DeflationCheckpoint, expected: dict):
    """Raise CheckpointError naming the first difference between a checkpoint and this run."""
    got = checkpoint.fingerprint
    for key in ("solver_version", "fvk", "poisson", "vertices", "mesh_sha256", "bending", "linear_solver"):
        if got.get(key) != expected.get(key):
            raise CheckpointError(f"checkpoint is for {key} = {got.get(key)!r}, this run has {expected.get(key)!r}")
    got_settings = _with_named_newton_defaults(got.get("settings"))
    if got_settings != expected.get("settings"):
        a, b = got_settings or {}, expected.get("settings") or {}
        diff = sorted(k for k in set(a) | set(b) if a.get(k) != b.get(k))
        raise CheckpointError(f"checkpoint was written with other settings ({', '.join(diff)})")


def _with_named_newton_defaults(settings: dict | None) -> dict | None:
    """A checkpoint's settings with the Newton settings it lacks at their defaults: those named
    after it was written (the Newton thresholds that were built-in constants, of the same value, in
    solver 0.7.2), so that such a checkpoint still resumes; and without refinement when it
    predates the ``refine`` setting."""
    if not settings:
        return settings
    settings = dict({"refine": None}, **settings)  # written before refinement existed: none
    if "newton" not in settings:
        return settings
    from .newton import NewtonSettings

    defaults = json.loads(json.dumps(asdict(NewtonSettings()), default=json_default))
    return dict(settings, newton=dict(defaults, **settings["newton"]))


_ARRAYS = ("x_last", "x_prev", "eigvec", "predictor_at")
#: A refined run's rest mesh (state.mesh): rest vertices, faces in their refinement labelling
#: (refine.AdaptiveMesh: the refinement edge opposite local vertex 0) and face generations.
_MESH_ARRAYS = ("mesh_x0", "mesh_faces", "mesh_generation")


def save_checkpoint(path, ckpt: DeflationCheckpoint):
    """Write ``ckpt`` to ``path`` (.npz: the arrays, and the rest as UTF-8 JSON bytes) atomically.

    Format v1, as written since solver 0.7 (JSON keys format, format_version, fingerprint,
    records, dvs, step, k, pending_probes, rng_state, buckle_axis, hold ([axis, targets] or
    null), mu_pd, counters, elapsed_seconds, resumes; arrays x_last, x_prev, eigvec,
    predictor_at, each only when present), plus optional keys that older files lack and older
    readers ignore: continuation (false: dropped, state.with_positions), hold_axis, stop_reason,
    refinements, and the arrays mesh_x0, mesh_faces, mesh_generation of a refined run's rest mesh
    (state.mesh), from which a resume rebuilds it (mesh.reference_from_mesh)."""
    st = ckpt.state
    meta = dict(format=FORMAT, format_version=FORMAT_VERSION, fingerprint=ckpt.fingerprint,
                records=[asdict(r) for r in st.records], dvs=list(st.dvs), step=st.step, k=st.k,
                pending_probes=list(st.pending_probes), rng_state=st.rng_state,
                buckle_axis=np.asarray(st.buckle_axis, float).tolist(),
                hold=None if st.hold is None else [np.asarray(a, float).tolist() for a in (st.hold.axis, st.hold.targets)],
                mu_pd=st.mu_pd, counters=st.counters, elapsed_seconds=st.elapsed_seconds,
                resumes=list(st.resumes), continuation=st.continuation is not None,
                hold_axis=None if st.hold_axis is None else np.asarray(st.hold_axis, float).tolist(),
                stop_reason=st.stop_reason, refinements=list(st.refinements))
    arrays = {name: np.asarray(getattr(st, name), float) for name in _ARRAYS if getattr(st, name) is not None}
    if st.mesh is not None:  # a refined rest mesh: its vertices, labelled faces and generations
        g = st.mesh.geometry
        arrays.update(mesh_x0=np.asarray(g.x0, float), mesh_faces=np.asarray(g.faces, np.int64),
                      mesh_generation=np.asarray(st.mesh.generation, np.int64))
    text = json.dumps(meta, default=json_default).encode()
    buf = io.BytesIO()
    np.savez(buf, meta=np.frombuffer(text, dtype=np.uint8), **arrays)
    atomic_write(Path(path), buf.getvalue())


def load_checkpoint(path) -> DeflationCheckpoint:
    """Read a checkpoint written by ``save_checkpoint`` (or by the solver before the state was
    one value: the same format); CheckpointError if it is not one."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(np.asarray(z["meta"], dtype=np.uint8).tobytes().decode())
            arrays = {name: np.array(z[name]) for name in _ARRAYS + _MESH_ARRAYS if name in z.files}
    except Exception as exc:  # noqa: BLE001 - zip, npy and JSON layers raise many kinds; all mean "unreadable"
        raise CheckpointError(f"{path}: not a readable deflation checkpoint ({exc.__class__.__name__}: {exc})") from exc
    if not isinstance(meta, dict) or meta.get("format") != FORMAT or meta.get("format_version") != FORMAT_VERSION:
        raise CheckpointError(f"{path}: not a deflation checkpoint of format {FORMAT} v{FORMAT_VERSION}")
    try:
        return DeflationCheckpoint(fingerprint=meta["fingerprint"], state=_state(meta, arrays))
    except Exception as exc:  # noqa: BLE001 - a well-formed file with wrong content
        raise CheckpointError(f"{path}: incomplete deflation checkpoint ({exc.__class__.__name__}: {exc})") from exc


def _state(meta: dict, arrays: dict) -> DeflationState:
    """The state stored in a checkpoint's JSON ``meta`` and ``arrays``."""
    hold = meta["hold"]
    hold = None if hold is None else DimpleHold(np.asarray(hold[0], float), np.asarray(hold[1], float))
    x_last = arrays["x_last"]
    at = arrays.get("predictor_at")
    # The predictor's factorisation is not stored: restore_solver refactorises it at ``at`` (its
    # volume is the last equilibrium's, known to the run, not to the file: NaN until then).
    predictor = None if at is None else Predictor(x_last, at, float("nan"), 1 if hold is None else 3)
    mu_pd = meta["mu_pd"]
    continuation = Continuation(hold=hold, mu_pd=None if mu_pd is None else float(mu_pd),
                                eigvec=arrays.get("eigvec"), predictor=predictor)
    # Files without "hold_axis" (all before the key existed) have the hold's own axis.
    hold_axis = meta.get("hold_axis", None if hold is None else hold.axis.tolist())
    return DeflationState(
        records=tuple(EquilibriumRecord(**r) for r in meta["records"]), x_last=x_last,
        x_prev=arrays.get("x_prev"), dvs=tuple(float(v) for v in meta["dvs"]), step=float(meta["step"]),
        k=int(meta["k"]), pending_probes=tuple(meta["pending_probes"]), rng_state=meta["rng_state"],
        buckle_axis=np.asarray(meta["buckle_axis"], float),
        continuation=continuation if meta.get("continuation", True) else None,
        hold_axis=None if hold_axis is None else np.asarray(hold_axis, float),
        counters=dict(meta["counters"]), elapsed_seconds=float(meta["elapsed_seconds"]),
        resumes=tuple(meta["resumes"]), stop_reason=meta.get("stop_reason"), mesh=_mesh(arrays),
        refinements=tuple(meta.get("refinements", ())))


def _mesh(arrays: dict):
    """The refined rest mesh stored with a state (None: the run's initial mesh)."""
    if "mesh_x0" not in arrays:
        return None
    return AdaptiveMesh(reference_from_mesh(arrays["mesh_x0"], arrays["mesh_faces"]),
                        np.asarray(arrays["mesh_generation"], np.int64))
