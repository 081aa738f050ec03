"""Batches of ``skinfit.compress`` on a Dask cluster (``dask.distributed``).

    from dask.distributed import Client
    import skinfit.dask

    client = Client("scheduler:8786")          # or LocalCluster(...)
    reports = skinfit.dask.compress_many(client, ["a.glb", "b.glb"], out_dir="out", bones=20)

One task per asset; each returns the asset's report (a dict with ``status: "ok"``) or, when the
asset fails, an error record (``status: "error"``, the input, the output, the message and the
exception's type) instead of failing the batch. Reports come back in the order of ``assets``.
Needs ``pip install dask distributed`` (``skinfit[dask]``).
"""

from __future__ import annotations

import os
from typing import Any, Dict, List, Optional, Sequence, Tuple, Union

import skinfit

Asset = Union[str, "os.PathLike[str]", Tuple[Any, Any]]


def compress_one(inputs: Any, output: str, options: Dict[str, Any]) -> Dict[str, Any]:
    """``skinfit.compress`` for one asset, its failure as an error record (what a task runs)."""
    try:
        return skinfit.compress(inputs, output, **options)
    except (ValueError, OSError, RuntimeError) as e:
        first = inputs if isinstance(inputs, (str, os.PathLike)) else inputs[0]
        return {
            "status": "error",
            "input": os.fspath(first),
            "output": os.fspath(output),
            "message": str(e),
            "error": type(e).__name__,
        }


def jobs(assets: Sequence[Asset], out_dir: Optional[str]) -> List[Tuple[Any, str]]:
    """(inputs, output) of each asset: a path goes to ``out_dir/STEM.glb`` (as the command
    line's ``--out-dir``); an ``(inputs, output)`` pair is taken as it is."""
    out = []
    for a in assets:
        if isinstance(a, tuple):
            out.append((a[0], os.fspath(a[1])))
            continue
        if out_dir is None:
            raise ValueError(f"{os.fspath(a)}: no output: give out_dir or (input, output) pairs")
        stem = os.path.splitext(os.path.basename(os.fspath(a)))[0]
        out.append((os.fspath(a), os.path.join(os.fspath(out_dir), stem + ".glb")))
    return out


def compress_many(
    client: Any,
    assets: Sequence[Asset],
    out_dir: Optional[str] = None,
    **options: Any,
) -> List[Dict[str, Any]]:
    """Compress every asset on ``client``'s workers; one report (or error record) per asset.

    ``options`` are those of :func:`skinfit.compress` (``progress`` excepted: a task has no
    caller to call back). Give ``threads=`` so that the tasks a worker runs at once do not
    oversubscribe its cores (default: each fit uses all of them).
    """
    if "progress" in options:
        raise TypeError("compress_many takes no progress callable")
    work = jobs(assets, out_dir)
    futures = client.map(
        compress_one,
        [i for i, _ in work],
        [o for _, o in work],
        [options] * len(work),
        pure=False,
    )
    return client.gather(futures)
