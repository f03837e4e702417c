"""Type stubs of the Rust extension ``sgm._sgm`` (the ``sgm`` package wraps it)."""

from typing import List, Optional, Tuple

import numpy as np
import numpy.typing as npt

class Predictor:
    def __init__(
        self,
        model: str,
        device: str = "cpu",
        robot: Optional[int] = None,
        max_unseen: float = 1.0,
        max_speed: float = 12.0,
        scene_modes: bool = False,
        min_risk: bool = False,
        cv_weight: float = 0.0,
    ) -> None: ...
    def update(
        self, t: float, ids: npt.NDArray[np.int64], xy: npt.NDArray[np.float64]
    ) -> None: ...
    def forecast(
        self,
    ) -> Tuple[
        npt.NDArray[np.int64],
        npt.NDArray[np.float64],
        npt.NDArray[np.float32],
        npt.NDArray[np.float64],
    ]: ...
    def reset(self) -> None: ...
    def tracked(self) -> List[int]: ...
    def grid(self) -> Tuple[float, int, int, int]: ...

def predict(
    model: str,
    positions: npt.NDArray[np.float32],
    mask: npt.NDArray[np.bool_],
    device: str = "cpu",
    batch_size: int = 64,
) -> Tuple[npt.NDArray[np.float32], npt.NDArray[np.float32]]: ...
def evaluate(
    model: str,
    data_dir: str,
    scene: Optional[str] = None,
    split: str = "test",
    device: str = "cpu",
    compare: bool = True,
    scene_modes: bool = False,
    min_risk: bool = False,
    cv_weight: float = 0.0,
) -> str: ...
def windows(
    data_dir: str, scene: str, split: str = "test"
) -> Tuple[npt.NDArray[np.float32], npt.NDArray[np.bool_], npt.NDArray[np.float64]]: ...
def shipped_models() -> Tuple[List[str], str]: ...
def reference_stream(
    model: str, path: str, device: str = "cpu", robot: Optional[int] = None
) -> str: ...
