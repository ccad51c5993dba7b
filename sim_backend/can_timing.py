"""Exact classic-CAN frame length on the wire, stuff bits included.

The frame is built bit by bit (SOF, arbitration, control, data, CRC-15), stuffed after
every five equal bits from SOF to the end of the CRC, then the fixed tail (CRC delimiter,
ACK slot and delimiter, 7-bit EOF, 3-bit intermission) is added [sensor_facts §11.3].
"""

from __future__ import annotations

from functools import lru_cache

CRC15_POLY = 0x4599
TAIL_BITS = 1 + 2 + 7 + 3  # CRC delimiter, ACK slot + delimiter, EOF, intermission


def _bits(value: int, n: int) -> list[int]:
    return [(value >> (n - 1 - i)) & 1 for i in range(n)]


def crc15(bits: list[int]) -> int:
    crc = 0
    for b in bits:
        nxt = b ^ ((crc >> 14) & 1)
        crc = (crc << 1) & 0x7FFF
        if nxt:
            crc ^= CRC15_POLY
    return crc


def stuffed_count(bits: list[int]) -> int:
    """Number of stuff bits the transmitter inserts into ``bits``."""
    stuff = 0
    run_bit = -1
    run = 0
    for b in bits:
        if b == run_bit:
            run += 1
        else:
            run_bit, run = b, 1
        if run == 5:
            stuff += 1
            # the stuff bit is the complement and starts a new run of length 1
            run_bit, run = 1 - b, 1
    return stuff


@lru_cache(maxsize=65536)
def frame_bits(arbitration_id: int, is_extended: bool, data: bytes, is_remote: bool = False) -> int:
    """Bits on the wire for one classic data/remote frame, intermission included."""
    dlc = len(data)
    rtr = 1 if is_remote else 0
    if is_extended:
        base = (arbitration_id >> 18) & 0x7FF
        ext = arbitration_id & 0x3FFFF
        head = [0] + _bits(base, 11) + [1, 1] + _bits(ext, 18) + [rtr, 0, 0]
    else:
        head = [0] + _bits(arbitration_id & 0x7FF, 11) + [rtr, 0, 0]
    head += _bits(dlc, 4)
    if not is_remote:
        for byte in data:
            head += _bits(byte, 8)
    crc = crc15(head)
    stuffed_part = head + _bits(crc, 15)
    return len(stuffed_part) + stuffed_count(stuffed_part) + TAIL_BITS


def worst_case_bits(dlc: int, is_extended: bool = False) -> int:
    """Worst-case stuffed length: 55 + 10n (standard) or 80 + 10n (extended)."""
    if is_extended:
        return 8 * dlc + 67 + (54 + 8 * dlc - 1) // 4
    return 8 * dlc + 47 + (34 + 8 * dlc - 1) // 4
