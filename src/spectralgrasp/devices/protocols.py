"""Small device protocols. Simulated and real drivers implement the same ones.

A PRISM is a line camera plus a servo with an encoder. The acquisition code
(`devices.acquisition`) only talks to these protocols, so swapping the simulator for a
GenICam camera and a real servo changes no other line.

Clock rule: frame timestamps and encoder timestamps must be on one clock (hardware
trigger, PTP, or one host clock), because each frame's angle is the encoder interpolated
at the frame's mid-exposure time. A camera triggered by the encoder can instead latch the
angle into `Frame.encoder_angle_rad`, which then wins.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, Protocol, runtime_checkable

import numpy as np


@dataclass(frozen=True)
class Frame:
    """One line-scan frame in sensor layout."""

    data: np.ndarray  # uint16 (n_spectral_rows, width)
    timestamp_s: float  # mid-exposure, on the rig's clock
    frame_id: int  # camera's counter: gaps reveal dropped frames, repeats duplicates
    encoder_angle_rad: float | None = None  # latched by an encoder trigger, if any


@dataclass(frozen=True)
class EncoderSample:
    angle_rad: float  # prism angle theta, paper convention
    timestamp_s: float


@runtime_checkable
class LineCamera(Protocol):
    """A push-broom (line-scan) spectral camera."""

    @property
    def wavelength_nm(self) -> np.ndarray: ...

    @property
    def width_px(self) -> int: ...

    @property
    def saturation_dn(self) -> int: ...

    def connect(self) -> None: ...

    def disconnect(self) -> None: ...

    def configure(self, exposure_s: float, line_rate_hz: float) -> None: ...

    def start(self) -> None:
        """Start free-running acquisition at the configured line rate."""

    def grab(self, timeout_s: float = 1.0) -> Frame:
        """Next frame; raises DeviceTimeout if none arrives in time."""

    def stop(self) -> None: ...


@runtime_checkable
class ScanServo(Protocol):
    """The prism's servo and its encoder (angles in the paper's theta convention)."""

    def connect(self) -> None: ...

    def disconnect(self) -> None: ...

    def move_to(self, theta_rad: float, timeout_s: float = 10.0) -> None:
        """Move and wait until in position."""

    def start_sweep(self, theta_stop_rad: float, speed_rad_s: float) -> None:
        """Start moving at constant speed towards `theta_stop_rad`; returns at once."""

    def is_moving(self) -> bool: ...

    def encoder_samples(self) -> list[EncoderSample]:
        """Encoder readings since the last call (drains the buffer)."""

    def read_angle(self) -> EncoderSample: ...


ReferenceKind = Literal["dark", "white", "scene"]


@runtime_checkable
class ScanStage(Protocol):
    """What sits in front of the camera: the simulator swaps scenes, a real rig closes the
    shutter or asks the operator to place the white panel."""

    def prepare(self, kind: ReferenceKind) -> None: ...


@runtime_checkable
class SuctionCup(Protocol):
    """The Bernoulli cup's air valve (ravens' `Suction` shape). `is_active` reads the state back
    from the device (the relay's coil), not from what was last asked."""

    def connect(self) -> None: ...

    def disconnect(self) -> None: ...

    def activate(self) -> None: ...

    def release(self) -> None: ...

    def is_active(self) -> bool: ...
