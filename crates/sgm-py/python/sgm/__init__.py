"""Social Graph Mamba: pedestrian trajectory forecasts from Python.

Every person in a crowd gets K possible futures with probabilities. The model runs in Rust
(Burn); this package takes and returns numpy arrays.

- :class:`Predictor` follows a live stream of tracked people (``update`` each frame, then
  ``forecast``), as a robot's tracker feeds it.
- :func:`predict` forecasts whole scenes ``[B, N, T_obs, 2]`` at once.
- :func:`windows` gives a benchmark split's windows as the model reads them, and
  :func:`evaluate` scores a model on one as ``sgm-eval --json`` does.

Positions are in the model's units: metres for the ETH/UCY, simulated and SDD models (the SDD
model's own windows are pixels times each scene's metres per pixel). Errors are ``ValueError``
(bad input), ``FileNotFoundError`` (no such model or dataset) or ``RuntimeError`` (a backend
failure), with the Rust message.
"""

from __future__ import annotations

import json
import os
import threading
from dataclasses import dataclass
from typing import Any, Dict, List, Optional, Sequence, Tuple, Union

import numpy as np

from . import _sgm

__all__ = [
    "Forecast",
    "Predictor",
    "evaluate",
    "predict",
    "shipped_models",
    "windows",
]

Ids = Union[Sequence[int], Sequence[str], np.ndarray]


@dataclass(frozen=True)
class Forecast:
    """Everyone's forecast at the last frame, most probable mode first.

    Attributes:
        ids: ``[M]`` the tracked people, int64 or a list of str (as they were given).
        paths: ``[M, K, T', 2]`` float64, K futures of T' positions each.
        probs: ``[M, K]`` float32, each person's K probabilities (they sum to 1).
        times: ``[T']`` float64, the time of each predicted step (s).
    """

    ids: Union[np.ndarray, List[str]]
    paths: np.ndarray
    probs: np.ndarray
    times: np.ndarray


def _real_array(name: str, value: Any, dtype: Any, ndim: int) -> np.ndarray:
    """``value`` as a C-contiguous array of ``dtype``; only bool, integer and float input."""
    array = np.asarray(value)
    if array.dtype.kind not in "biuf":
        raise ValueError(f"{name} must hold numbers, got dtype {array.dtype}")
    if array.ndim != ndim:
        raise ValueError(f"{name} must have {ndim} dimensions, got shape {array.shape}")
    return np.ascontiguousarray(array, dtype=dtype)


class Predictor:
    """The streaming predictor of one model.

    Args:
        model: a model directory (``runs/hotel/best``, ``models/zara1``) or a shipped
            model's name (``"hotel"``, ``"sdd"``, ``"sim"``, ...; see :func:`shipped_models`).
        device: ``"cpu"`` (the default: ndarray where built), ``"ndarray"``, ``"flex"``,
            ``"wgpu"`` or ``"cuda"`` where the package was built with it.
        robot: the robot's id, forecast with everyone and used as the ego of the model's
            frame; ``None``: the most central person is.
        max_unseen: seconds an id may go unseen before it is dropped.
        max_speed: m/s; an id moving faster between two of its observations is refused (a
            tracker's id switch).
        scene_modes: reorder each person's paths so that the people's first (most probable)
            modes do not walk through each other (``sgm-predict --scene-modes``); the
            probabilities stay in place.
        min_risk: put first each person's path of least expected error under its own
            probabilities (``sgm-predict --min-risk``), before ``scene_modes``.
        cv_weight: with ``min_risk``, the weight of a constant-velocity prior in that error
            (``--cv-weight``; 0, the value chosen on val, is none).

    Ids are int64 (any integer dtype is converted; values must fit) or strings, which are
    echoed back unchanged; one predictor takes one kind. A refused frame raises ``ValueError``
    and leaves the predictor as it was. A predictor may be shared between threads (calls are
    serialised); the GIL is released while the model runs.
    """

    def __init__(
        self,
        model: Union[str, os.PathLike],
        device: str = "cpu",
        robot: Optional[Union[int, str]] = None,
        max_unseen: float = 1.0,
        max_speed: float = 12.0,
        scene_modes: bool = False,
        min_risk: bool = False,
        cv_weight: float = 0.0,
    ) -> None:
        self._names: Dict[str, int] = {}
        self._strings: List[str] = []
        self._kind: Optional[str] = None
        self._lock = threading.Lock()
        internal_robot = None
        if isinstance(robot, str):
            self._kind = "str"
            internal_robot = self._intern([robot])[0]
        elif robot is not None:
            self._kind = "int"
            internal_robot = int(robot)
        self._inner = _sgm.Predictor(
            os.fspath(model),
            device,
            internal_robot,
            float(max_unseen),
            float(max_speed),
            bool(scene_modes),
            bool(min_risk),
            float(cv_weight),
        )

    def _intern(self, names: Sequence[str]) -> List[int]:
        out = []
        for name in names:
            if name not in self._names:
                self._names[name] = len(self._strings)
                self._strings.append(name)
            out.append(self._names[name])
        return out

    def _ids(self, ids: Ids) -> np.ndarray:
        if isinstance(ids, np.ndarray) and ids.dtype.kind in "US":
            ids = ids.tolist()
        if isinstance(ids, (list, tuple)) and ids and all(isinstance(i, str) for i in ids):
            kind = "str"
        elif isinstance(ids, str):
            raise ValueError("ids must be a sequence of ids, not one str")
        else:
            kind = "int"
        if len(ids) and self._kind not in (None, kind):
            raise ValueError(
                f"ids are {kind}s, but this predictor was given {self._kind} ids: "
                "one predictor takes one kind"
            )
        if kind == "str":
            self._kind = kind
            return np.asarray(self._intern(list(ids)), dtype=np.int64)
        array = np.asarray(ids)
        if array.size == 0:
            return np.zeros(0, dtype=np.int64)
        if array.ndim != 1:
            raise ValueError(f"ids must be [N], got shape {array.shape}")
        if array.dtype.kind == "O" and all(isinstance(i, int) for i in array.tolist()):
            values = array.tolist()
        elif array.dtype.kind in "iu":
            values = array.tolist()
        else:
            raise ValueError(f"ids must be integers or strings, got dtype {array.dtype}")
        for v in values:
            if not -(2**63) <= v < 2**63:
                raise ValueError(f"id {v} does not fit in int64")
        self._kind = "int"
        return np.asarray(values, dtype=np.int64)

    def update(self, t: float, ids: Ids, xy: Any) -> None:
        """Takes the frame at time ``t`` (s): ``ids [N]`` and positions ``xy [N, 2]``."""
        with self._lock:
            internal = self._ids(ids)
            if len(internal) == 0 and np.size(xy) == 0:
                positions = np.zeros((0, 2))
            else:
                positions = _real_array("xy", xy, np.float64, 2)
            try:
                self._inner.update(float(t), internal, positions)
            except ValueError as e:
                raise ValueError(self._rename(str(e))) from None

    def _rename(self, message: str) -> str:
        """A predictor error (``id 3 at ...``) with the caller's string id in place of ours."""
        if self._kind != "str" or not message.startswith("id "):
            return message
        head, _, rest = message[3:].partition(" ")
        try:
            return f"id {self._strings[int(head)]!r} {rest}"
        except (ValueError, IndexError):
            return message

    def forecast(self) -> Forecast:
        """The forecast of everyone tracked (see :class:`Forecast`)."""
        with self._lock:
            ids, paths, probs, times = self._inner.forecast()
            if self._kind == "str":
                return Forecast([self._strings[i] for i in ids.tolist()], paths, probs, times)
            return Forecast(ids, paths, probs, times)

    def reset(self) -> None:
        """Forgets every track; the model stays loaded and the ids keep their kind."""
        with self._lock:
            self._inner.reset()

    @property
    def grid(self) -> Tuple[float, int, int, int]:
        """``(dt, T_obs, T', K)``: the model's step (s), observed and predicted steps, modes."""
        return self._inner.grid()


def predict(
    model: Union[str, os.PathLike],
    positions: Any,
    mask: Any = None,
    device: str = "cpu",
    batch_size: int = 64,
) -> Tuple[np.ndarray, np.ndarray]:
    """Forecasts whole scenes.

    Args:
        model: a model directory or a shipped model's name.
        positions: ``[B, N, T_obs, 2]`` observed positions, model units (metres).
        mask: ``[B, N]`` bool, the real agents; padded agents must come after the real ones.
            ``None``: every agent is real.
        device: as for :class:`Predictor`.
        batch_size: scenes per forward.

    Returns:
        ``(paths [B, N, K, T', 2] float32, probs [B, N, K] float32)``; padded agents are 0.
    """
    x = _real_array("positions", positions, np.float32, 4)
    if mask is None:
        m = np.ones(x.shape[:2], dtype=bool)
    else:
        m = np.asarray(mask)
        if m.dtype.kind not in "biu":
            raise ValueError(f"mask must be bool, got dtype {m.dtype}")
        m = np.ascontiguousarray(m != 0)
    if int(batch_size) < 1:
        raise ValueError("batch_size must be at least 1")
    return _sgm.predict(os.fspath(model), x, m, device, int(batch_size))


def evaluate(
    model: Union[str, os.PathLike],
    data_dir: Union[str, os.PathLike, None] = None,
    scene: Optional[str] = None,
    split: str = "test",
    device: str = "cpu",
    compare: bool = True,
    scene_modes: bool = False,
    min_risk: bool = False,
    cv_weight: float = 0.0,
) -> Dict[str, Any]:
    """Scores a model on a split: the dict ``sgm-eval --json`` writes.

    Args:
        model: a model directory or a shipped model's name.
        data_dir: the data directory (default ``$SGM_DATA_DIR``, else ``datasets``).
        scene: an ETH/UCY scene, ``"sdd"`` or ``"sim"``; ``None``: the model's own.
        split: ``"train"``, ``"val"`` or ``"test"``.
        compare: also score CVM and CVM-S on the same windows (``"baselines"``).
        scene_modes: pick each agent's most probable mode so that the scene's most probable
            modes do not walk through each other (``sgm-eval --scene-modes``), and add CVM-S
            with the same rule to the baselines; minADE / minFDE do not change.
        min_risk: report as each agent's most probable mode its mode of least expected ADE
            under its own mixture (``sgm-eval --min-risk``), before ``scene_modes``; the
            baselines get CVM-S with the same rules.
        cv_weight: with ``min_risk``, the weight of a constant-velocity prior in that risk
            (``--cv-weight``; 0, the value chosen on val, is the mixture alone).
    """
    if data_dir is None:
        data_dir = os.environ.get("SGM_DATA_DIR", "datasets")
    text = _sgm.evaluate(
        os.fspath(model),
        os.fspath(data_dir),
        scene,
        split,
        device,
        compare,
        scene_modes,
        min_risk,
        float(cv_weight),
    )
    return json.loads(text)


def windows(
    scene: str,
    split: str = "test",
    data_dir: Union[str, os.PathLike, None] = None,
) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A benchmark split's windows, padded to its largest.

    Returns:
        ``(positions [W, N, T_obs + T', 2] float32, mask [W, N] bool, coord_scale [W])``:
        observed and future positions in model units (native units × coord_scale).
    """
    if data_dir is None:
        data_dir = os.environ.get("SGM_DATA_DIR", "datasets")
    return _sgm.windows(os.fspath(data_dir), scene, split)


def shipped_models() -> Tuple[List[str], str]:
    """The shipped models' names, and the folder they are looked up in (``$SGM_MODELS_DIR``,
    else the ``models/`` folder of the repository the package was built from)."""
    names, folder = _sgm.shipped_models()
    return list(names), folder
