"""Measurement models: the `MeasurementModel` protocol and the registry the `model` key names.

A model turns one update epoch (`Epoch`: the interval's samples, attitudes, wheel speeds and
covariance integrals, the nominal state at its end) into an `Update` (z, H, R and dz/dk of the
wheel-radius consider parameter). The built-in models are listed in `BUILTIN` by module and
class and imported when first asked for (as python-can's interface table); `register` adds one
at run time. A fourth model is one new file here and one line in `BUILTIN`.

``selectable`` models are what `FilterConfig.model` accepts (`MODELS`, a live view of the
registry); the standstill update is registered too but chosen by the core at a detected
standstill, not configured.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from typing import TYPE_CHECKING, ClassVar, NamedTuple, Protocol, overload

import numpy as np

from wheelinsd.core.layout import BG, across
from wheelinsd.errors import ConfigError
from wheelinsd.plugins import load_target

if TYPE_CHECKING:
    from wheelinsd.core.config import FilterConfig
    from wheelinsd.core.models import Wheel
    from wheelinsd.core.navstate import NavState

BUILTIN: dict[str, tuple[str, bool]] = {
    # name: ("module:Class", selectable)
    "velocity": ("wheelinsd.core.measurements.velocity:VelocityModel", True),
    "displacement": ("wheelinsd.core.measurements.displacement:DisplacementModel", True),
    "contact": ("wheelinsd.core.measurements.contact:ContactModel", True),
    "standstill": ("wheelinsd.core.measurements.standstill:StandstillUpdate", False),
}


class Update(NamedTuple):
    """One measurement update: innovation (INS-predicted minus measured), its Jacobian with
    respect to the 21-state error, noise covariance, and dz/dk of the relative wheel-radius
    error k (None: the radius does not enter)."""

    z: np.ndarray
    H: np.ndarray
    R: np.ndarray
    h_k: np.ndarray | None = None


class Epoch(NamedTuple):
    """What the core knows at an update epoch, the interval's k samples in time order (a
    NamedTuple: built once per epoch, it costs a fraction of a dataclass)."""

    t: np.ndarray
    """(k,) sample times, s."""
    dt: np.ndarray
    """(k,) steps; the first from the previous epoch's last sample."""
    gyro: np.ndarray
    """(k, 3) corrected angular rates, b, rad/s."""
    c_all: np.ndarray
    """(k, 3, 3) C_b^n after each sample."""
    speed: np.ndarray
    """(k,) wheel speeds (`models.wheel_speed`), m/s."""
    sums: np.ndarray
    """(j, 27) the covariance propagation's integrals over its sub-intervals (layout.TERM_*)."""
    c_bn: np.ndarray
    """C_b^n at the end (c_all[-1])."""
    c_nv: np.ndarray
    """C_n^v of the level vehicle at the end (`models.vehicle_frame`)."""
    v_n: np.ndarray
    """IMU velocity in n at the end, m/s."""
    r_n: np.ndarray
    """IMU position in n at the end, m."""
    moments: np.ndarray | None = None
    """`epocharrays.forward_moments` from the compiled epoch kernel when the model asks for
    them (``wants_moments``); else None (the model computes them in numpy: the same bits)."""
    wheel_path: np.ndarray | None = None
    """The same function's wheel path, or None."""

    @property
    def w(self) -> np.ndarray:
        """The last corrected rate."""
        w: np.ndarray = self.gyro[-1]
        return w


class MeasurementModel(Protocol):
    """What the core asks of a measurement model."""

    name: ClassVar[str]
    selectable: ClassVar[bool]

    def __init__(self, config: FilterConfig, wheel: Wheel) -> None: ...

    def start(self, wheel_centre: np.ndarray, lever_n: np.ndarray) -> None:
        """Navigation starts: the wheel centre at ``wheel_centre`` (n), C_b^n l = ``lever_n``."""

    def measure(self, epoch: Epoch) -> Update:
        """The update of one epoch."""

    def settle(self, nav: NavState, speed: float) -> None:
        """The epoch is over (its update fed back, or rejected); ``speed``: its last wheel
        speed. Interval models keep what the next epoch starts from."""

    def shift(self, centre_n: np.ndarray, lever_n: np.ndarray) -> None:
        """An outside correction (`core.dual`) moved the wheel centre by ``centre_n`` and
        C_b^n l by ``lever_n`` (n): interval models move what the interval started from."""

    def use_wheel(self, config: FilterConfig, wheel: Wheel) -> None:
        """The configured wheel changed (`FilterCore.set_wheel_radius`)."""


def misalignment_columns(H: np.ndarray, w: np.ndarray, spin: int) -> np.ndarray:
    """dz/dm of the two gyro misalignment states (`layout.GYRO_MISALIGNMENT`) of a model that
    reads the rate ``w`` at one instant: the misalignment adds m_j w_a to axis j (a = ``spin``)
    as a bias adds b_j, so its columns are the gyro-bias columns of those axes times w_a."""
    cols: np.ndarray = H[:, [BG + j for j in across(spin)]] * w[spin]
    return cols


class ModelBase:
    """No-op `start` and `settle` for models that see one instant only."""

    name: ClassVar[str]
    selectable: ClassVar[bool] = True
    wants_moments: ClassVar[bool] = False
    """True: the core fills `Epoch.moments` and `Epoch.wheel_path`."""

    def __init__(self, config: FilterConfig, wheel: Wheel) -> None:
        self.config = config
        self.wheel = wheel

    def start(self, wheel_centre: np.ndarray, lever_n: np.ndarray) -> None:
        return None

    def settle(self, nav: NavState, speed: float) -> None:
        return None

    def shift(self, centre_n: np.ndarray, lever_n: np.ndarray) -> None:
        return None

    def use_wheel(self, config: FilterConfig, wheel: Wheel) -> None:
        self.config = config
        self.wheel = wheel

    def misalignment_columns(self, epoch: Epoch, update: Update, spin: int) -> np.ndarray:
        """The columns of the gyro misalignment states for this epoch's ``update`` (asked
        only when they are estimated): the rate at the epoch's last sample
        (`misalignment_columns`)."""
        return misalignment_columns(update.H, epoch.w, spin)


_REGISTERED: dict[str, type[MeasurementModel]] = {}


def register(cls: type[MeasurementModel]) -> type[MeasurementModel]:
    """Add a model class under its ``name`` (usable as a decorator); a name may be taken once."""
    if cls.name in BUILTIN or cls.name in _REGISTERED:
        raise ValueError(f"a measurement model named {cls.name!r} is already registered")
    _REGISTERED[cls.name] = cls
    return cls


def unregister(name: str) -> None:
    """Remove a model added by `register` (the built-in ones stay)."""
    del _REGISTERED[name]


def names(selectable_only: bool = True) -> tuple[str, ...]:
    """Registered model names, the built-in ones first (only those `model` may name)."""
    out = [n for n, (_, sel) in BUILTIN.items() if sel or not selectable_only]
    out += [n for n, c in _REGISTERED.items() if c.selectable or not selectable_only]
    return tuple(out)


def model_class(name: str) -> type[MeasurementModel]:
    """The class registered as ``name``; ConfigError naming `model` if there is none."""
    if name in _REGISTERED:
        return _REGISTERED[name]
    if name not in BUILTIN:
        raise ConfigError("model", f"{name!r} is not one of {', '.join(names())}")
    cls: type[MeasurementModel] = load_target(BUILTIN[name][0])  # type: ignore[assignment]
    return cls


class _Names(Sequence[str]):
    """The selectable model names as a sequence that follows the registry."""

    @overload
    def __getitem__(self, index: int) -> str: ...
    @overload
    def __getitem__(self, index: slice) -> Sequence[str]: ...
    def __getitem__(self, index: int | slice) -> str | Sequence[str]:
        return names()[index]

    def __len__(self) -> int:
        return len(names())

    def __iter__(self) -> Iterator[str]:
        return iter(names())

    def __contains__(self, value: object) -> bool:
        return value in names()

    def __repr__(self) -> str:
        return repr(names())


MODELS: Sequence[str] = _Names()
"""The names `FilterConfig.model` accepts, in registry order (live: includes registered ones)."""
