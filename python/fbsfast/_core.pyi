# Type stubs of the compiled core (rust/fbsfast-py). The documented API is
# fbsfast.*; these are what it calls. Checked against the module by
# `python -m mypy.stubtest fbsfast._core` in the test command.
from collections.abc import Sequence
from typing import final

import numpy as np
from numpy.typing import NDArray

from fbsfast.auralisation import SynthesisOptions
from fbsfast.data.options import SolveOptions
from fbsfast.ema.poles import LscfOptions
from fbsfast.measure.options import ExponentialWindow, ForceWindow, WelchOptions
from fbsfast.tpa import Regularisation

__all__ = [
    "svd", "pinv", "kernel", "kept_count", "CouplingProblem", "NonFiniteError", "symmetrise", "modal_sum",
    "mck_receptance", "pair_gram", "smooth", "semm", "sandwich", "rigid_idms",
    "available_threads", "uses_gathers", "_debug_panic", "__version__", "MAX_THREADS", "identify_forces", "predict",
    "welch", "window", "lscf", "eigenvalues", "Convolver",
    "WelchAccumulator", "fletcher32", "fletcher32_matches",
]

__version__: str
MAX_THREADS: int

_C128 = NDArray[np.complex128]
_F64 = NDArray[np.float64]
_I64 = NDArray[np.int64]
#: ``(rank (nf,) int64, cond (nf,) float64, used (nf,) uint8 0=svd 1=lu, singular_values (nf, k) | None)``
_RawInfo = tuple[_I64, _F64, NDArray[np.uint8], _F64 | None]
#: a sparse operator as CSR arrays ``(indptr, indices, data, m, n)``
_Csr = tuple[_I64, _I64, _C128, int, int]

class NonFiniteError(ValueError):
    arg: str
    line: int | None
    row: int | None
    col: int | None

@final
class CouplingProblem:
    def __new__(
        cls,
        blocks: list[_C128],
        names: list[str],
        bu: _C128 | _Csr,
        bf: _C128 | _Csr | None = None,
        *,
        row_maps: list[list[int]] | None = None,
        col_maps: list[list[int]] | None = None,
        negated: list[bool] | None = None,
        flexibility: _C128 | None = None,
    ) -> CouplingProblem: ...
    @property
    def n_dofs(self) -> int: ...
    @property
    def n_constraints(self) -> int: ...
    @property
    def n_lines(self) -> int: ...
    @property
    def n_blocks(self) -> int: ...
    @property
    def uses_gathers(self) -> bool: ...
    def couple(
        self, rows: list[int], cols: list[int], options: SolveOptions, return_info: bool = False
    ) -> tuple[_C128, _RawInfo | None]: ...
    def blocks(self, rows: list[int], cols: list[int], threads: int) -> tuple[_C128, _C128, _C128, _C128]: ...
    def adjoints(self, rows: list[int], cols: list[int], options: SolveOptions) -> tuple[_C128, _C128, _C128]: ...
    def sweep(
        self,
        rows: list[int],
        cols: list[int],
        flex_diag: _C128 | None,
        flex_full: _C128 | None,
        full_per_line: bool,
        options: SolveOptions,
    ) -> _C128: ...
    def monte_carlo(
        self,
        rows: list[int],
        cols: list[int],
        parts: Sequence[
            tuple[_I64, _I64, _F64, _I64, _I64, _F64, _F64 | None, _C128 | None, _F64 | None, _F64 | None]
        ],
        n: int,
        seed: int,
        common_random_numbers: bool,
        levels: Sequence[float],
        keep_samples: bool,
        options: SolveOptions,
    ) -> tuple[_C128, _F64, _F64, _F64, _C128 | None]: ...
    def forces(
        self, cols: list[int], options: SolveOptions, rows: list[int] | None = None, return_info: bool = False
    ) -> tuple[_C128, _C128 | None, _C128 | None, _RawInfo | None]: ...
    def interface_singular_values(self, threads: int) -> _F64: ...

def svd(a: _C128, compute_uv: bool, threads: int) -> _F64 | tuple[_C128, _F64, _C128]: ...
def pinv(a: _C128, options: SolveOptions, return_info: bool = False) -> tuple[_C128, _RawInfo | None]: ...
def kernel(
    x: _C128, c: _C128, y: _C128, options: SolveOptions, return_info: bool = False
) -> tuple[_C128, _RawInfo | None]: ...
def kept_count(sv: _F64, options: SolveOptions) -> _I64: ...
def symmetrise(
    h: _C128, pairs: list[tuple[int, int, int, int]], bands: list[tuple[int, int]], method: str, threads: int
) -> tuple[_C128, _F64]: ...
def pair_gram(
    h: _C128, pairs: list[tuple[int, int, int, int]], bands: list[tuple[int, int]], threads: int
) -> tuple[_F64, _F64, _C128]: ...
def smooth(
    h: _C128,
    bands: list[tuple[int, int]],
    n_components: int | None,
    energy: float | None,
    axis: str,
    threads: int,
) -> tuple[_C128, _F64, _I64]: ...
def modal_sum(l: _F64 | _C128, r: _F64 | _C128, d: _C128, threads: int) -> _C128: ...  # noqa: E741
def mck_receptance(
    n: int,
    m: tuple[_I64, _I64, _C128],
    k: tuple[_I64, _I64, _C128],
    c: tuple[_I64, _I64, _C128] | None,
    omega: _F64,
    outputs: list[int],
    inputs: list[int],
    threads: int,
    terms: list[tuple[tuple[_I64, _I64, _C128], _C128]] | None = None,
    loads: _C128 | None = None,
    projection: _C128 | None = None,
) -> _C128: ...
def semm(
    y: _C128,
    overlay: _C128,
    channels: _I64,
    impacts: _I64,
    rows: _I64,
    cols: _I64,
    kind: str,
    root_weights: _F64 | None,
    comp: SolveOptions,
    eq: SolveOptions,
    out: _C128 | None = None,
) -> _C128: ...
def sandwich(
    y: _C128,
    rows: _I64,
    left: _C128 | None,
    cols: _I64,
    right: _C128 | None,
    threads: int,
    rows_passed: _I64 | None = None,
    cols_passed: _I64 | None = None,
) -> _C128: ...
def rigid_idms(
    positions: _F64,
    directions: _F64,
    rotational: list[bool],
    origin: tuple[float, float, float],
    axes: tuple[tuple[float, float, float], tuple[float, float, float], tuple[float, float, float]],
) -> _F64: ...
def identify_forces(
    h: _C128,
    responses: _C128,
    csd: bool,
    options: Regularisation,
    given: _F64 | None = None,
    band: NDArray[np.int64] | None = None,
) -> tuple[_C128, dict[str, _F64]]: ...
def predict(y: _C128, forces: _C128, csd: bool, threads: int) -> _C128: ...
def welch(
    x: NDArray[np.float64] | NDArray[np.float32],
    fs: float,
    references: _I64,
    responses: _I64,
    options: WelchOptions,
) -> tuple[_C128, _C128, _F64, _C128 | None, int]: ...
@final
class Convolver:
    def __new__(
        cls, filters: _F64, targets: _I64, inputs: _I64, n_targets: int, n_inputs: int, options: SynthesisOptions
    ) -> Convolver: ...
    def process(
        self, input: _F64, paths: _F64 | NDArray[np.float32], total: _F64 | NDArray[np.float32] | None = None
    ) -> None: ...
    def reset(self) -> None: ...
    def fft_floor(self, n_samples: int) -> None: ...
    @property
    def dtype(self) -> str: ...
    @property
    def fft_len(self) -> int: ...
    @property
    def filter_len(self) -> int: ...
    @property
    def hop(self) -> int: ...
    @property
    def n_paths(self) -> int: ...
    @property
    def samples_done(self) -> int: ...

def window(window: str | ForceWindow | ExponentialWindow | _F64, nperseg: int, fs: float) -> _F64: ...
def lscf(
    frf: _C128, omega: _F64, options: LscfOptions
) -> tuple[float, _I64, _C128, _C128, _I64]: ...
def eigenvalues(a: _F64) -> _C128: ...
@final
class WelchAccumulator:
    def __new__(
        cls,
        n_channels: int,
        fs: float,
        references: _I64,
        responses: _I64,
        options: WelchOptions,
    ) -> WelchAccumulator: ...
    def add(self, x: NDArray[np.float64] | NDArray[np.float32], first_sample: int = 0) -> int: ...
    @property
    def n_averages(self) -> int: ...
    def finish(self) -> tuple[_C128, _C128, _F64, _C128 | None, int]: ...

def available_threads() -> int: ...
def uses_gathers(b: _C128) -> bool: ...
def _debug_panic() -> None: ...

def fletcher32(data: NDArray[np.uint8]) -> int: ...
def fletcher32_matches(data: NDArray[np.uint8], stored: int) -> bool: ...
