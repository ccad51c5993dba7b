"""SPI: one full-duplex transfer per chip-select assertion."""

from typing import Protocol


class SpiDevice(Protocol):
    """One chip select on one controller.

    ``transfer`` clocks ``tx`` out while clocking the same number of bytes in, with CS held
    low for the whole call. ``mode`` (0..3) and ``speed_hz`` are set before transfers.
    """

    name: str
    mode: int
    speed_hz: int

    def transfer(self, tx: bytes) -> bytes: ...
