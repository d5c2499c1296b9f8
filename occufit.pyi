"""Type stubs of the occufit Python module (src/python/; reference: docs/python.md)."""
from os import PathLike
from typing import Any, Callable, Iterator, Mapping, Optional, Sequence, Tuple, Union

import numpy as np
import numpy.typing as npt

__version__: str

Path = Union[str, PathLike]
ArrayLike = npt.ArrayLike
Model = Union[None, Mapping[str, Any], "Fit", Path]
Progress = Union[None, bool, Callable[[int, int, str], Any]]

class OccufitError(Exception):
    """A request that cannot be carried out, or a file that cannot be read or written."""

class DataError(OccufitError):
    """Bad input: one located problem a line (`file:line:column: field `x`: message`)."""
    problems: list[dict[str, Any]]
    report: dict[str, Any]  # only from check(): the whole `occufit check --json` report

class OccufitWarning(UserWarning): ...

class Trial:
    id: str
    file: str
    subject: dict[str, Any]
    onset_given_s: Optional[float]
    time_s: np.ndarray
    accel_x_mps2: Optional[np.ndarray]
    accel_y_mps2: Optional[np.ndarray]
    angles: dict[str, np.ndarray]
    belt_force_kN: Optional[np.ndarray]
    def columns(self) -> dict[str, np.ndarray]: ...
    def onset(self, plane: Optional[str] = None) -> Optional[Tuple[float, str]]: ...

class Dataset:
    dir: str
    name: str
    maneuver: str
    planes: list[str]
    default_window_s: float
    trial_ids: list[str]
    trials: list[Trial]
    warnings: list[str]
    def __len__(self) -> int: ...
    def __getitem__(self, key: Union[int, str]) -> Trial: ...
    def __iter__(self) -> Iterator[Trial]: ...

class Fit:
    trial_id: str
    plane: str
    file: str
    reused: bool
    cost: float
    onset_s: float
    window_s: float
    reaction_time_s: Union[float, dict[str, float]]
    parameters: dict[str, float]
    intervals: dict[str, Tuple[float, float]]
    identifiability: dict[str, dict[str, Any]]
    identified_rule: str
    channels: dict[str, dict[str, Any]]
    correlation: np.ndarray
    information: Optional[dict[str, Any]]
    ratings: dict[str, dict[str, Any]]
    model: dict[str, Any]
    record: dict[str, Any]
    def to_json(self) -> str: ...

class FitResults:
    fits: list[Fit]
    out_dir: str
    costs: dict[str, float]
    parameters: dict[str, dict[str, float]]
    intervals: dict[str, dict[str, Tuple[float, float]]]
    identifiability: dict[str, dict[str, dict[str, Any]]]
    ratings: dict[str, dict[str, dict[str, Any]]]
    def keys(self) -> list[str]: ...
    def summary_csv(self) -> str: ...
    def to_frame(self) -> Any: ...
    def __len__(self) -> int: ...
    def __getitem__(self, key: Union[int, str]) -> Fit: ...
    def __iter__(self) -> Iterator[Fit]: ...

def simulate(model: Model, time_s: ArrayLike, accel_x_mps2: Optional[ArrayLike] = None, accel_y_mps2: Optional[ArrayLike] = None,
             *, full_precision: bool = False) -> dict[str, np.ndarray]: ...
def load_dataset(path: Path) -> Dataset: ...
def check(path: Path) -> dict[str, Any]: ...
def fit(dataset_or_path: Union[Dataset, Path], model: Model = None, trials: Union[None, str, Sequence[str]] = None, seed: int = 0,
        threads: Optional[int] = None, progress: Progress = None, *, out: Optional[Path] = None, force: bool = False,
        window_s: Optional[float] = None, particles: Optional[int] = None, iterations: Optional[int] = None,
        polish_starts: Optional[int] = None, polish_iterations: Optional[int] = None, scale_by_subject: bool = False,
        warm_from: Optional[Path] = None, planes_apart: bool = False) -> FitResults: ...
def compare(dataset_or_path: Union[Dataset, Path], models: Optional[Sequence[Path]] = None, seed: int = 0, threads: Optional[int] = None,
            progress: Progress = None, *, out: Optional[Path] = None, force: bool = False, window_s: Optional[float] = None,
            particles: Optional[int] = None, iterations: Optional[int] = None, polish_starts: Optional[int] = None,
            polish_iterations: Optional[int] = None, scale_by_subject: bool = False) -> Optional[dict[str, Any]]: ...
def corridor(dataset_or_path: Union[Dataset, Path], window_s: Optional[float] = None, from_s: float = 0.0, method: str = "pointwise",
             progress: Progress = None) -> Union[dict[str, np.ndarray], dict[str, Any]]: ...
def types(dataset_or_path: Union[Dataset, Path], fits: Optional[Path] = None, window_s: Optional[float] = None,
          bounds: str = "extremes") -> dict[str, Any]: ...
def defaults(dataset_or_path: Union[Dataset, Path], fits: Optional[Path] = None, out: Optional[Path] = None, bounds: str = "extremes",
             window_s: Optional[float] = None, seed: int = 0, compare: Optional[Path] = None, model: Optional[Path] = None,
             progress: Progress = None) -> dict[str, Any]: ...
def rate(reference: Tuple[ArrayLike, ArrayLike], comparison: Tuple[ArrayLike, ArrayLike]) -> dict[str, Any]: ...
def report(dataset_or_path: Union[Dataset, Path], fits: Optional[Path] = None, defaults: Optional[Path] = None, out: Optional[Path] = None,
           bounds: str = "extremes", compare: Optional[Path] = None, progress: Progress = None) -> dict[str, Any]: ...
def fmu(model: Model, kind: str, path: Path, library: Optional[Path] = None) -> str: ...
def default_model(plane: str = "sagittal", example: bool = False) -> dict[str, Any]: ...
