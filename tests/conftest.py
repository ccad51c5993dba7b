import pytest

from sim_backend.clock import SimClock
from sim_backend.world import World


@pytest.fixture
def world() -> World:
    return World(seed=1)


@pytest.fixture
def clock(world: World) -> SimClock:
    return SimClock(world)
