"""`SimulatedSuctionCup`: the valve as an in-memory coil, for runs without the relay board.

The cell's physics simulation decides what the cup holds; this only keeps the valve's state, with
the same connect / read-back contract as `devices.suction_modbus.ModbusSuctionCup`.
"""

from __future__ import annotations

from spectralgrasp.errors import DeviceError


class SimulatedSuctionCup:
    def __init__(self) -> None:
        self.device = "suction (simulated)"
        self._connected = False
        self._coil = False
        self.switch_count = 0  # valve cycles: a real valve's wear counter

    def connect(self) -> None:
        self._connected = True

    def disconnect(self) -> None:
        self._connected = False

    def activate(self) -> None:
        self._set(True)

    def release(self) -> None:
        self._set(False)

    def is_active(self) -> bool:
        self._need()
        return self._coil

    def identify(self) -> dict[str, str]:
        return {"vendor": "SpectralGrasp", "product_code": "simulated valve", "revision": "1"}

    def _set(self, on: bool) -> None:
        self._need()
        if self._coil != on:
            self.switch_count += 1
        self._coil = on

    def _need(self) -> None:
        if not self._connected:
            raise DeviceError(self.device, "not connected", "call connect() first")
