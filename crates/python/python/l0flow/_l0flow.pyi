"""Type stubs of the native module (the Rust binding); see ``help(l0flow)``."""

import os
from typing import Any, Callable, Literal, Sequence, final, overload

import numpy as np
import numpy.typing as npt

__version__: str
__all__ = [
    "BackendError",
    "Flow",
    "NumericalError",
    "__version__",
    "_default_params",
    "_space",
    "_space_at",
    "_space_weights",
    "error",
    "interpolate",
    "load",
    "load_flow",
    "main",
    "register",
    "save",
]

_Anim = npt.NDArray[np.float32] | npt.NDArray[np.float64] | str | os.PathLike[str]
_PathArg = str | os.PathLike[str]
_FrameArg = tuple[int, int] | str | None
_GridArg = str | tuple[int, int, int, int] | None
_ProgressArg = bool | Callable[[int, int, float], Any] | None
_Backend = Literal["cpu", "gpu", "auto"]

class BackendError(RuntimeError): ...
class NumericalError(RuntimeError): ...

@final
class Flow:
    @property
    def u(self) -> npt.NDArray[np.float32]: ...
    @property
    def report(self) -> dict[str, Any] | None: ...
    @property
    def shape(self) -> tuple[int, int, int, int]: ...
    @property
    def full_shape(self) -> tuple[int, int, int, int]: ...
    def save(self, path: _PathArg) -> os.PathLike[str]: ...

def register(
    source: _Anim,
    target: _Anim,
    *,
    method: Literal["l0", "l2"] = "l0",
    backend: _Backend = "cpu",
    grid: _GridArg = None,
    max_cells: int | None = None,
    gradient: Literal["source", "target", "mean"] = "source",
    levels: int | None = None,
    band: float = 5.0,
    beta_s: float | None = None,
    beta_t: float = 0.01,
    beta_time: float = 0.0,
    beta_a0: float = 0.5,
    beta_max: float = 2.0,
    kappa: float = 1.0,
    l0_iters: int = 6,
    l0_levels: int = 1,
    beta_coarse: float = 1.0,
    stop_patience: int = 2,
    stop_factor_finest: float = 0.92,
    l0_step_factor: float = 0.98,
    l0_min_kept: float = 0.01,
    tol: float = 0.02,
    tol_finest_max: float = 0.1,
    solver: Literal["pcg", "mg", "jacobi"] = "pcg",
    max_residual_iters: int = 8,
    project: bool = True,
    redistance: bool = True,
    frames: _FrameArg = None,
    sanitize: bool = False,
    progress: _ProgressArg = None,
) -> Flow: ...
@overload
def interpolate(
    a: _Anim,
    b: _Anim,
    flow_ab: Flow | _PathArg,
    flow_ba: Flow | _PathArg | None = None,
    *,
    alpha: float = 0.5,
    scheme: Literal["material", "scaled"] = "material",
    keep_volume: bool = True,
    backend: _Backend = "cpu",
    out: None = None,
    format: Literal["uni"] = "uni",
    output_frames: None = None,
    frames: _FrameArg = None,
    sanitize: bool = False,
    progress: bool = False,
) -> npt.NDArray[np.float32]: ...
@overload
def interpolate(
    a: _Anim,
    b: _Anim,
    flow_ab: Flow | _PathArg,
    flow_ba: Flow | _PathArg | None = None,
    *,
    alpha: Sequence[float],
    scheme: Literal["material", "scaled"] = "material",
    keep_volume: bool = True,
    backend: _Backend = "cpu",
    out: None = None,
    format: Literal["uni"] = "uni",
    output_frames: None = None,
    frames: _FrameArg = None,
    sanitize: bool = False,
    progress: bool = False,
) -> list[npt.NDArray[np.float32]]: ...
@overload
def interpolate(
    a: _PathArg,
    b: _PathArg,
    flow_ab: Flow | _PathArg,
    flow_ba: Flow | _PathArg | None = None,
    *,
    alpha: float | Sequence[float] = 0.5,
    scheme: Literal["material", "scaled"] = "material",
    keep_volume: bool = True,
    backend: _Backend = "cpu",
    out: _PathArg,
    format: Literal["uni", "vdb", "npy", "obj", "ply"] = "uni",
    output_frames: tuple[int, int] | str | None = None,
    frames: _FrameArg = None,
    sanitize: bool = False,
    progress: bool = False,
) -> dict[str, Any]: ...
def error(
    a: _Anim,
    b: _Anim,
    flow: Flow | _PathArg | None = None,
    *,
    backend: _Backend = "cpu",
    frames: _FrameArg = None,
    sanitize: bool = False,
) -> dict[str, Any]: ...
def load(path: _PathArg, *, frames: _FrameArg = None, sanitize: bool = False) -> npt.NDArray[np.float32]: ...
def save(
    path: _PathArg,
    phi: npt.NDArray[np.float32] | npt.NDArray[np.float64],
    *,
    format: Literal["uni", "vdb", "npy", "obj", "ply"] | None = None,
    like: _PathArg | None = None,
    first_frame: int | None = None,
) -> os.PathLike[str]: ...
def load_flow(path: _PathArg) -> Flow: ...
def main() -> int: ...
def _default_params() -> dict[str, Any]: ...
def _space(args: list[str], *, progress: _ProgressArg = None) -> None: ...
def _space_at(
    space: _PathArg,
    point: list[float],
    *,
    scheme: str | None = None,
    keep_volume: bool = True,
    backend: str | None = None,
    frames: _FrameArg = None,
    sanitize: bool = False,
) -> npt.NDArray[np.float32]: ...
def _space_weights(space: _PathArg, point: list[float]) -> list[float]: ...
