"""Fast paths in the device models and the register map give the bytes the per-byte /
per-draw code gave: burst reads sliced once per range, batched noise draws, table CRC-8,
sub-steps that skip the interpolation when nothing is crossed."""

from __future__ import annotations

import copy

import numpy as np
import pytest

from hal.errors import CrcError
from hal.i2c import I2cMsg
from hal.regmap import PerByteCrc8Framing, _crc8_bitwise, crc8
from sim_backend.device_model import RegDef, RegisterFileModel, UnexpectedAccess
from sim_backend.models.bno055 import Bno055Model
from sim_backend.models.bq769x0 import Bq76940Model
from sim_backend.models.strip_sensor import StripSensorModel
from sim_backend.models.tachometer import (
    SubstepMotion,
    TachometerModel,
    _hermite_crossing,
    _hermite_tangents,
    crossing_time,
    monotone_hermite,
)
from sim_backend.mounting import mount
from sim_backend.world import World


class _Chip(RegisterFileModel):
    REGS = (*(RegDef(a, reset=a * 3 & 0xFF) for a in range(0x10, 0x20)),
            RegDef(0x21, reset=0x55), RegDef(0x22, readable=False, writable=True))


def _slow(model: RegisterFileModel, addr: int, n: int) -> bytes:
    return bytes(model.read_reg(addr + i) for i in range(n))


def test_register_file_burst_fast_path_matches_per_byte_reads() -> None:
    m = _Chip(World(seed=1), "chip")
    for addr in range(0x10, 0x20):
        for n in range(1, 0x20 - addr + 1):
            assert m.read_burst(addr, n) == _slow(m, addr, n)
    with pytest.raises(UnexpectedAccess):
        m.read_burst(0x1E, 4)  # 0x20 is undefined
    with pytest.raises(UnexpectedAccess):
        m.read_burst(0x1E, 4)  # and still refused once the range is cached
    with pytest.raises(UnexpectedAccess):
        m.read_burst(0x21, 2)  # 0x22 is write-only
    m.faults.stuck = {0x12: 0xAA}  # a stuck register wins over the fast path
    assert m.read_burst(0x10, 4) == bytes([0x30, 0x33, 0xAA, 0x39])


def _scalar_noise15(model: Bno055Model) -> list[float]:
    sig = (model.noise_eul, model.noise_grv, model.noise_lia, model.noise_gyr, model.noise_mag)
    return [model.noise(s) for s in sig for _ in range(3)]


@pytest.mark.parametrize("params", [{}, {"noise_scale": 0.0}, {"noise_gyro_radps": 0.0},
                                    {"noise_scale": 2.5}])
def test_bno055_batched_noise_is_the_scalar_stream(params: dict) -> None:
    m = Bno055Model(World(seed=4), "imu", params)
    ref = copy.deepcopy(m)
    for _ in range(200):
        assert m._noise15() == _scalar_noise15(ref)
    assert m.rng.random() == ref.rng.random()


def test_bno055_burst_fast_path_matches_per_byte_reads() -> None:
    w = World(seed=2)
    m = Bno055Model(w, "imu", {"boot_time_ns": 0})
    w.advance_to(1_000_000)
    m.i2c_transfer([I2cMsg.write(0x28, bytes([0x3D, 0x0C]))])  # NDOF
    w.advance_to(50_000_000)
    for addr, n in ((0x00, 7), (0x08, 51), (0x35, 6), (0x08, 45)):
        ref = copy.deepcopy(m)
        got = m.read_burst(addr, n)
        ref.refresh()
        assert got == _slow(ref, addr, n)
        w.advance_to(w.t_ns + 10_000_000)
    with pytest.raises(UnexpectedAccess):
        m.read_burst(0x6A, 2)  # 0x6B is undefined on page 0


def _scalar_conversion_noise(model: Bq76940Model, reduced: np.ndarray
                             ) -> tuple[list[float], list[float]]:
    """One ``rng.normal`` per cell input (x2 over a reduced window), then one per TS input."""
    scale = model.noise_scale
    if scale == 0.0:
        return [0.0] * model.variant.inputs, [0.0] * model.variant.ts
    cell = [float(model.rng.normal(0.0, model.cell_noise_v * (2.0 if r else 1.0) * scale))
            for r in reduced]
    ts = [float(model.rng.normal(0.0, model.ts_noise_counts * scale))
          for _ in range(model.variant.ts)]
    return cell, ts


@pytest.mark.parametrize("params", [{}, {"noise_scale": 0.0}, {"cell_noise_v": 0.0},
                                    {"ts_noise_counts": 0.0}, {"noise_scale": 3.0}])
def test_bq769x0_batched_noise_is_the_scalar_stream(params: dict) -> None:
    m = Bq76940Model(World(seed=9), "bq", params)
    ref = copy.deepcopy(m)
    rng = np.random.default_rng(1)
    for _ in range(50):
        reduced = rng.random(m.variant.inputs) < 0.3
        cell, ts = m._conversion_noise(reduced)
        assert (cell, ts) == _scalar_conversion_noise(ref, reduced)


def test_crc8_table_matches_bit_loop() -> None:
    rng = np.random.default_rng(0)
    for poly in (0x07, 0x31, 0x1D):
        for init in (0x00, 0xFF, 0x5A):
            for n in range(6):
                for _ in range(50):
                    data = rng.integers(0, 256, n).tolist()
                    assert crc8(data, poly, init) == _crc8_bitwise(data, poly, init)


def test_crc_unframe_matches_per_byte_crc() -> None:
    f = PerByteCrc8Framing()
    data = bytes(range(0, 200, 7))
    raw = bytearray()
    for i, b in enumerate(data):
        raw += bytes([b, crc8([(0x08 << 1) | 1, b] if i == 0 else [b])])
    assert f.unframe_read(0x08, bytes(raw)) == data
    raw[5] ^= 1
    with pytest.raises(CrcError):
        f.unframe_read(0x08, bytes(raw))


def _reference_step(self: SubstepMotion, t_ns: int, dt_s: float) -> None:
    """The sub-step as it was: interpolate every step, then look for crossings."""
    t0, x0, v0 = self._last
    x1, v1 = self.coordinate(t_ns)
    self._last = (t_ns, x1, v1)
    if t_ns <= t0 or x1 == x0:
        return
    f = monotone_hermite(x0, v0, x1, v1, (t_ns - t0) * 1e-9)
    upward = x1 > x0
    lo, hi = (x0, x1) if upward else (x1, x0)
    found = [(crossing_time(t0, t_ns, f, b, upward), b, tag)
             for b, tag in self.boundaries(lo, hi)]
    found.sort(key=lambda c: (c[0], c[1]) if upward else (c[0], -c[1]))
    for t, b, tag in found:
        self.on_cross(t, b, tag, upward)


class _Wheel:
    def __init__(self, world: World) -> None:
        self.pod = world.pod

    def step(self, t_ns: int, dt_s: float) -> None:
        t = t_ns * 1e-9
        w = 300.0 * t * (2.0 - t) if t < 2.0 else -5.0  # spin up, slow, turn back slowly
        self.pod.wheel_omega_radps = w
        self.pod.wheel_angle_rad += w * dt_s


def _tach_edges(reference: bool) -> list[tuple[int, bool]]:
    world = World(seed=5)
    world.add_physics(_Wheel(world))
    model = TachometerModel(world, "tach", {"ppr": 8})
    if reference:
        model.step = _reference_step.__get__(model)  # type: ignore[method-assign]
    (line,) = mount(model, "gpio", clock_now=lambda: world.t_ns)
    world.advance_to(2_500_000_000)
    return [(e.t_ns, e.rising) for e in line.read_edge_events()]


def test_tachometer_edges_unchanged() -> None:
    fast, ref = _tach_edges(False), _tach_edges(True)
    assert len(fast) > 1000 and fast == ref


def test_inline_hermite_crossing_matches_crossing_time() -> None:
    rnd = np.random.default_rng(12)
    for _ in range(3000):
        x0 = float(rnd.uniform(-1e4, 1e4))
        d = float(rnd.choice([1e-9, 1e-4, 0.05, 1.0])) * float(rnd.choice([-1.0, 1.0]))
        x1 = x0 + d
        v0, v1 = (float(v) for v in rnd.uniform(-2.0, 2.0, 2) * abs(d) / 1e-3)
        t0 = int(rnd.integers(0, 10**9))
        t1 = t0 + int(rnd.choice([1, 2, 1000, 1_000_000]))
        f = monotone_hermite(x0, v0, x1, v1, (t1 - t0) * 1e-9)
        m0, m1 = _hermite_tangents(x0, v0, x1, v1, (t1 - t0) * 1e-9)
        up = x1 > x0
        for q in rnd.uniform(0.0, 1.0, 3):
            b = float(x0 + q * d)
            assert _hermite_crossing(t0, t1, x0, m0, x1, m1, b, up) == crossing_time(
                t0, t1, f, b, up)


class _Pod:
    def __init__(self, world: World) -> None:
        self.pod = world.pod

    def step(self, t_ns: int, dt_s: float) -> None:
        t = t_ns * 1e-9
        v = 40.0 * t if t < 3.0 else 120.0 - 45.0 * (t - 3.0)  # out and back past strips
        self.pod.velocity_mps = v
        self.pod.position_m += v * dt_s


def _strip_edges(reference: bool) -> list[tuple[str, int, bool]]:
    world = World(seed=8)
    world.add_physics(_Pod(world))
    world.track.missing_strips = {2}
    model = StripSensorModel(world, "strips", {"jitter_ns": 20_000.0})
    if reference:
        model.step = _reference_step.__get__(model)  # type: ignore[method-assign]
    lines = mount(model, "gpio", clock_now=lambda: world.t_ns)
    world.advance_to(7_000_000_000)
    return [(ln.name, e.t_ns, e.rising) for ln in lines for e in ln.read_edge_events()]


def test_strip_edges_unchanged() -> None:
    fast, ref = _strip_edges(False), _strip_edges(True)
    assert len(fast) > 20 and fast == ref
