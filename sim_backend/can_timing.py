"""Exact classic-CAN frame length on the wire, stuff bits included.

The frame is built as its bit string (SOF, arbitration, control, data, CRC-15), stuffed
after every five equal bits from SOF to the end of the CRC, then the fixed tail (CRC
delimiter, ACK slot and delimiter, 7-bit EOF, 3-bit intermission) is added
[sensor_facts §11.3]. The CRC runs bit by bit over the header and by a 256-entry table over
the data bytes; stuffing is counted run by run.
"""

from __future__ import annotations

from functools import lru_cache
import re

CRC15_POLY = 0x4599
TAIL_BITS = 1 + 2 + 7 + 3  # CRC delimiter, ACK slot + delimiter, EOF, intermission


def _crc15_bit(crc: int, bit: int) -> int:
    nxt = bit ^ ((crc >> 14) & 1)
    crc = (crc << 1) & 0x7FFF
    return crc ^ CRC15_POLY if nxt else crc


def _make_table() -> list[int]:
    table = []
    for byte in range(256):
        crc = 0
        for i in range(8):
            crc = _crc15_bit(crc, (byte >> (7 - i)) & 1)
        table.append(crc)
    return table


_TABLE = _make_table()
_RUNS = re.compile(r"0+|1+")


def crc15(bits: list[int] | str) -> int:
    """CRC-15/CAN over a bit sequence (ints or a '0'/'1' string)."""
    crc = 0
    for b in bits:
        crc = _crc15_bit(crc, int(b))
    return crc


def _crc15_bytes(crc: int, data: bytes) -> int:
    for byte in data:
        crc = ((crc << 8) & 0x7FFF) ^ _TABLE[((crc >> 7) ^ byte) & 0xFF]
    return crc


def stuffed_count(bits: list[int] | str) -> int:
    """Number of stuff bits the transmitter inserts into ``bits``.

    Within a run of equal bits a stuff bit follows every fifth; a stuff bit that ends a run
    has the value of the next run and counts as its first bit.
    """
    if not isinstance(bits, str):
        bits = "".join("1" if b else "0" for b in bits)
    stuff = 0
    carry = 0
    for run in _RUNS.findall(bits):
        e = len(run) + carry
        stuff += e // 5
        carry = 1 if e % 5 == 0 else 0
    return stuff


@lru_cache(maxsize=8192)
def _header(arbitration_id: int, is_extended: bool, dlc: int, is_remote: bool) -> tuple[str, int]:
    """Header bit string and the CRC register after it (cached: one per message type)."""
    rtr = "1" if is_remote else "0"
    if is_extended:
        base = (arbitration_id >> 18) & 0x7FF
        ext = arbitration_id & 0x3FFFF
        head = f"0{base:011b}11{ext:018b}{rtr}00{dlc:04b}"
    else:
        head = f"0{arbitration_id & 0x7FF:011b}{rtr}00{dlc:04b}"
    return head, crc15(head)


_BYTE_BITS = [f"{b:08b}" for b in range(256)]


@lru_cache(maxsize=65536)
def frame_bits(arbitration_id: int, is_extended: bool, data: bytes, is_remote: bool = False) -> int:
    """Bits on the wire for one classic data/remote frame, intermission included."""
    head, head_crc = _header(arbitration_id, is_extended, len(data), is_remote)
    body = b"" if is_remote else bytes(data)
    crc = _crc15_bytes(head_crc, body)
    stuffed_part = head + "".join([_BYTE_BITS[b] for b in body]) + f"{crc:015b}"
    return len(stuffed_part) + stuffed_count(stuffed_part) + TAIL_BITS


def worst_case_bits(dlc: int, is_extended: bool = False) -> int:
    """Worst-case stuffed length: 55 + 10n (standard) or 80 + 10n (extended)."""
    if is_extended:
        return 8 * dlc + 67 + (54 + 8 * dlc - 1) // 4
    return 8 * dlc + 47 + (34 + 8 * dlc - 1) // 4
