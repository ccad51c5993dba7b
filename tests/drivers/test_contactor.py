from __future__ import annotations

from drivers.contactor import Contactor
from sim_backend.clock import SimClock
from sim_backend.models.contactor import ContactorModel
from sim_backend.mounting import mount
from sim_backend.world import World

MS = 1_000_000


def _rig():
    world = World(seed=1)
    clock = SimClock(world)
    model = ContactorModel(world, "k1", {"switch_ms": 20})
    lines = mount(model, "gpio", clock_now=clock.now_ns)
    drv = Contactor("k1", lines, {"settle_ms": 50})
    drv.probe()
    return world, clock, model, drv


def test_open_is_confirmed_by_the_aux_contact_after_the_switch_time() -> None:
    world, clock, model, drv = _rig()
    assert drv.poll(0).closed == 1.0 and world.elec.hv_contactor_closed
    drv.command(False, 0)
    clock.sleep_until(10 * MS)
    assert drv.poll(clock.now_ns()).closed == 1.0  # still moving
    clock.sleep_until(25 * MS)
    s = drv.poll(clock.now_ns())
    assert s.closed == 0.0 and not s.mismatch and not world.elec.hv_contactor_closed


def test_welded_contactor_is_a_mismatch() -> None:
    world, clock, model, drv = _rig()
    model.inject("welded")
    drv.command(False, 0)
    clock.sleep_until(60 * MS)
    s = drv.poll(clock.now_ns())
    assert s.closed == 1.0 and s.mismatch and drv.mismatches == 1
    assert world.elec.hv_contactor_closed
