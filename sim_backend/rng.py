"""Seeded random streams: one independent, reproducible stream per named consumer."""

import zlib

import numpy as np


def stream(seed: int, name: str) -> np.random.Generator:
    """A generator that depends only on (seed, name), so adding a device never shifts
    the noise of another one."""
    return np.random.default_rng(np.random.SeedSequence([int(seed), zlib.crc32(name.encode())]))
