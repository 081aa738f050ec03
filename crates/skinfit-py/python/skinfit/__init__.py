"""skinfit: linear blend skinning (LBS) decomposition of mesh animations.

Given a mesh animation (N vertices over P frames), find B bones with a 3x4 transform per frame
and at most K weights per vertex such that ``v'_i^p = sum_b w_ib T_b^p v_i^rest`` reproduces
it. numpy arrays go in and come out; files go through the same pipeline as the ``skinfit``
command (``compress``, ``inspect``). See docs/python.md.

Every option has the name and default of the Rust ``FitOptions`` field it sets (the L-BFGS
ones prefixed ``lbfgs_``). Calls release the GIL while they solve; Ctrl-C (KeyboardInterrupt)
stops them at the solver's next iteration; ``progress`` receives every iteration record (a
dict: phase, iteration, sq_error, erms, objective, decrease) on the calling thread, and an
exception it raises stops the call. Bad arrays or options raise ``ValueError``, files that
cannot be read or written ``OSError``, each with one line saying what is wrong.
"""

from __future__ import annotations

import os
from typing import Any, Callable, Dict, Optional, Sequence, Union

from . import _skinfit
from ._skinfit import Fit

__all__ = ["Fit", "fit", "search", "reconstruct", "compress", "inspect", "__version__"]
__version__: str = _skinfit.__version__

ArrayLike = Any
Progress = Optional[Callable[[Dict[str, Any]], Any]]
PathLike = Union[str, "os.PathLike[str]"]

# The defaults below are FitOptions::default()'s (tests/test_api.py checks them against
# _skinfit.defaults()).


def fit(
    rest: ArrayLike,
    frames: ArrayLike,
    *,
    bones: int = 16,
    max_influences: Optional[int] = None,
    method: str = "reduced",
    init: str = "auto",
    bone_model: str = "rigid",
    seed: int = 0,
    iterations: int = 30,
    tolerance: float = 1e-4,
    patience: int = 1,
    reduced_tolerance: float = 1e-2,
    basis_tolerance: float = 1e-4,
    swap_stage: bool = True,
    relocations: int = 1,
    prune: float = 0.3,
    prune_sample_vertices: int = 2048,
    prune_sample_frames: int = 40,
    trades: int = 3,
    trade_bones: int = 2,
    trade_gain: float = 1e-3,
    splits: int = 0,
    restarts: int = 1,
    smooth: float = 0.0,
    lbfgs_ftol: float = 1e-9,
    lbfgs_lambda: float = 100.0,
    lbfgs_max_iterations: int = 300,
    lbfgs_memory: int = 10,
    triangles: Optional[ArrayLike] = None,
    skeleton: bool = False,
    skeleton_iterations: int = 200,
    skeleton_lbfgs_iterations: int = 300,
    threads: Optional[int] = None,
    progress: Progress = None,
) -> Fit:
    """Fit an LBS model with ``bones`` bones to an animation.

    Args:
        rest: (N, 3) rest positions (float64; other dtypes and layouts are converted). The
            command line uses a point cache's frame 0 as its rest pose.
        frames: (P, N, 3) positions per frame (stored as float32, as the command line reads
            them; a C-contiguous float32 array is not copied twice).
        bones: B, the number of bones.
        max_influences: K, the most bones per vertex (1..8); default 4, or B when B < 4.
        method: "reduced" (alternation against a reduced trajectory basis, the default),
            "linear" (alternating least squares), "lbfgs", or "both" (linear, then L-BFGS).
        init: "auto" (cluster the trajectories into B rigid parts) or "random-weights".
        bone_model: "rigid" (rotation + translation) or "affine" (any 3x4).
        seed: seed of every random choice; a fit is deterministic for a seed, whatever the
            number of threads.
        iterations: most linear iterations.
        tolerance, patience: the linear method stops when the error's relative decrease stays
            below ``tolerance`` for ``patience`` iterations.
        reduced_tolerance: the reduced method stops when its error falls by less than this
            per iteration (mean over 5).
        basis_tolerance: the reduced method's basis leaves out at most this share of the
            motion.
        swap_stage: the reduced method's swap search, in every weight update and in the
            swap stage that ends a converged run.
        relocations: bone relocations the reduced method tries once converged (0..16).
        prune: the pruning start of the reduced method: cluster ceil((1 + prune)·B) bones,
            remove the cheapest until B are left, then trade bones while a trade pays
            (0..4; 0 = cluster B bones).
        prune_sample_vertices, prune_sample_frames: the pruning start runs on a strided sample
            of about this many vertices and frames (all when fewer; 1 or more).
        trades: most trades the pruning start tries: each adds ``trade_bones`` bones where
            the error is largest, converges, removes as many and keeps the result if it
            lowers the squared error by more than the share ``trade_gain`` (0..16; 0 = none).
        trade_bones: bones one trade adds and removes (1 or more).
        trade_gain: the share a trade (or a split) must lower the squared error by to be
            kept (0..1).
        splits: most splits the pruning start tries after its trades: the bone with the most
            error gives half its vertices to the most redundant bone, kept if it pays
            ``trade_gain`` (0..16; 0 = none).
        restarts: runs of the pruning start from clusterings of different seeds (the first
            ``seed``'s), the one of least error going on: less dependence on the seed, at
            about one pruning start's time each (1..32).
        smooth: weight smoothness over mesh neighbours (needs ``triangles``; 0 = off).
        lbfgs_ftol, lbfgs_lambda, lbfgs_max_iterations, lbfgs_memory: the L-BFGS method's
            stopping tolerance, affinity penalty, iteration cap and memory.
        triangles: optional (T, 3) vertex indices of the mesh (for ``smooth`` and
            ``skeleton``).
        skeleton: find a joint hierarchy over the bones and re-fit under it; the result then
            has ``parents`` and ``joints``.
        skeleton_iterations: most iterations of that re-fit.
        skeleton_lbfgs_iterations: most iterations of L-BFGS on the rig after it (it stops
            earlier by its own test; 0 = none).
        threads: worker threads (default: all cores).
        progress: called with every iteration record (a dict).

    Returns:
        A :class:`Fit`: ``weights`` and ``indices`` (N, K), ``transforms`` (P, B, 3, 4), the
        error figures, ``history`` and ``stop``.

    Raises:
        ValueError: a bad shape, a non-finite position, an option out of range.
        KeyboardInterrupt: Ctrl-C during the fit.
    """
    options = _options(locals(), exclude=("rest", "frames", "triangles", "progress"))
    return _skinfit.fit(rest, frames, triangles, options, progress)


def search(
    rest: ArrayLike,
    frames: ArrayLike,
    *,
    max_error: Union[float, str, None] = None,
    max_distance: Union[float, str, None] = None,
    max_bones: int = 128,
    max_influences: Optional[int] = None,
    method: str = "reduced",
    init: str = "auto",
    bone_model: str = "rigid",
    seed: int = 0,
    triangles: Optional[ArrayLike] = None,
    skeleton: bool = False,
    threads: Optional[int] = None,
    progress: Progress = None,
    **options: Any,
) -> Fit:
    """Fit the fewest bones (at most ``max_bones``) that meet an error budget.

    Args:
        max_error: the most coordinate RMS error (the fit's ``rms``): a number in model
            units, or text as the command line takes it ("0.5mm", "0.1%" of the rest pose's
            bounding-box diagonal).
        max_distance: the most any vertex may move from the input in any frame (units as
            ``max_error``). With both, both must hold; one of them is required.
        max_bones: the most bones the search may use.
        **options: any other option of :func:`fit`.

    Returns:
        A :class:`Fit`, with ``met`` (whether it meets the target) and ``curve`` (every fit the
        search made: bones, stage, error).
    """
    named = _options(locals(), exclude=("rest", "frames", "triangles", "progress", "options"))
    named.update(options)
    return _skinfit.search(rest, frames, triangles, named, progress)


def reconstruct(
    rest: ArrayLike, weights: ArrayLike, indices: ArrayLike, transforms: ArrayLike
) -> Any:
    """Positions (P, N, 3) float64 of an LBS model: ``sum_k weights[i,k] T[p, indices[i,k]] rest[i]``.

    ``transforms`` is (P, B, 3, 4) or (P, B, 4, 4). Works on any model (a :class:`Fit`'s or
    another tool's); ``Fit.reconstruct(rest)`` is this on a fit.
    """
    return _skinfit.reconstruct(rest, weights, indices, transforms)


def compress(
    inputs: Union[PathLike, Sequence[PathLike]],
    output: PathLike,
    *,
    progress: Progress = None,
    **options: Any,
) -> Dict[str, Any]:
    """Compress animated meshes into a skinned glTF file, as ``skinfit compress INPUT OUTPUT``.

    Args:
        inputs: one input (.glb, .gltf, .pc2 with ``mesh=``, a directory of .obj frames), or
            several .obj frames.
        output: the .glb or .gltf to write (whole or not at all).
        **options: the options of :func:`fit` and :func:`search` (``bones``, ``max_error``,
            ``skeleton``, ``threads``, ...), and ``mesh`` (a .pc2's rest .obj), ``clip``,
            ``fps``, ``merge``, ``max_memory`` (MiB), ``force`` (overwrite ``output``),
            ``keep_skeleton`` (keep a skinned input's rig and turn its animated morph targets
            into ``bones`` joints added to it, as ``--keep-skeleton``).

    Returns:
        The report, as ``skinfit compress --report`` writes it, as a dict.

    Raises:
        OSError: an input cannot be read or the output written.
        ValueError: a malformed input or a bad option.
    """
    if isinstance(inputs, (str, bytes, os.PathLike)):
        inputs = [inputs]
    paths = [os.fspath(p) for p in inputs]
    for key in ("mesh",):
        if options.get(key) is not None:
            options[key] = os.fspath(options[key])
    return _skinfit.compress(paths, os.fspath(output), options, progress)


def inspect(
    path: PathLike,
    *,
    mesh: Optional[PathLike] = None,
    clip: Optional[str] = None,
    fps: Optional[float] = None,
    merge: bool = False,
    bones: int = 16,
) -> str:
    """What an input holds (meshes, clips, frames, the bandwidth at ``bones`` bones), as
    ``skinfit inspect`` prints it."""
    options = {
        "mesh": None if mesh is None else os.fspath(mesh),
        "clip": clip,
        "fps": fps,
        "merge": merge,
        "bones": bones,
    }
    return _skinfit.inspect(os.fspath(path), options)


def _options(values: Dict[str, Any], exclude: Sequence[str]) -> Dict[str, Any]:
    return {k: v for k, v in values.items() if k not in exclude}
