# Type stubs of the extension module skinfit._skinfit (crates/skinfit-py/src/lib.rs).
# The public functions are skinfit.fit & co. (skinfit/__init__.py), which pass their keyword
# options here as one dict.
from typing import Any, Callable, Dict, List, Optional, Sequence, Tuple, final

import numpy as np
import numpy.typing as npt

__all__ = ["Fit", "fit", "search", "reconstruct", "compress", "inspect", "defaults", "__version__"]
__version__: str

@final
class Fit:
    """A fitted LBS model and how the solver got there."""

    weights: npt.NDArray[np.float64]
    """(N, K) weights, >= 0, summing to 1 per vertex; unused slots are 0, heaviest first."""
    indices: npt.NDArray[np.int32]
    """(N, K) bone of each weight (0 in unused slots)."""
    transforms: npt.NDArray[np.float64]
    """(P, B, 3, 4) bone transforms [M | t], rest pose -> frame p."""
    bones: int
    """B."""
    max_influences: int
    """K."""
    erms: float
    """100 * ||V - V'||_F / sqrt(3NP)."""
    disper: float
    """100 * ||V - V'||_F / ||V - V_avg||_F (V_avg: each frame's centroid)."""
    max_avg_dist: float
    """Mean over frames of the largest vertex distance."""
    rms: float
    """Coordinate RMS error, ||V - V'||_F / sqrt(3NP), in model units."""
    max: float
    """The largest distance of any vertex in any frame."""
    erms_diag: float
    """1000 * rms / diag."""
    diag: float
    """The rest pose's bounding-box diagonal."""
    history: List[Dict[str, Any]]
    """Every iteration record: phase, iteration, sq_error, erms, objective, decrease."""
    stops: List[Tuple[str, str]]
    """How each solver phase that ran stopped: (phase, "converged" | "iteration cap" | "no progress")."""
    stop: str
    """How the last phase stopped."""
    parents: Optional[npt.NDArray[np.int64]]
    """With skeleton=True: (B,) each bone's parent, -1 for the root."""
    joints: Optional[npt.NDArray[np.float64]]
    """With skeleton=True: (B, 3) each bone's rest joint."""
    met: Optional[bool]
    """For a search: whether the fit meets the target."""
    curve: Optional[List[Dict[str, Any]]]
    """For a search: every fit it made (bones, stage, error, ...)."""
    def transforms_4x4(self) -> npt.NDArray[np.float64]:
        """(P, B, 4, 4) homogeneous bone transforms."""
    def reconstruct(self, rest: npt.ArrayLike) -> npt.NDArray[np.float64]:
        """(P, N, 3) positions of the model on rest."""

def fit(
    rest: npt.ArrayLike,
    frames: npt.ArrayLike,
    triangles: Optional[npt.ArrayLike] = ...,
    options: Optional[Dict[str, Any]] = ...,
    progress: Optional[Callable[[Dict[str, Any]], Any]] = ...,
) -> Fit: ...
def search(
    rest: npt.ArrayLike,
    frames: npt.ArrayLike,
    triangles: Optional[npt.ArrayLike] = ...,
    options: Optional[Dict[str, Any]] = ...,
    progress: Optional[Callable[[Dict[str, Any]], Any]] = ...,
) -> Fit: ...
def reconstruct(
    rest: npt.ArrayLike,
    weights: npt.ArrayLike,
    indices: npt.ArrayLike,
    transforms: npt.ArrayLike,
) -> npt.NDArray[np.float64]: ...
def compress(
    inputs: Sequence[str],
    output: str,
    options: Optional[Dict[str, Any]] = ...,
    progress: Optional[Callable[[Dict[str, Any]], Any]] = ...,
) -> Dict[str, Any]: ...
def inspect(path: str, options: Optional[Dict[str, Any]] = ...) -> str: ...
def defaults() -> Dict[str, Any]: ...
