"""Board files: the five shipped ones load; bad ones are refused naming file, field, value."""

from __future__ import annotations

from pathlib import Path

import pytest

from boards.loader import SIM_BOARDS, board_path, build_sim, load_boards
from boards.schema import BoardFileError, load_board_file
from drivers.registry import driver_classes

GOOD = """
board = "t"
nodes = ["front"]
[[i2c]]
name = "i2c0"
device = "/dev/i2c-0"
[[devices]]
name = "bmp280"
compatible = "bosch,bmp280"
node = "front"
bus = "i2c0"
address = 0x76
"""


def _write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "board.toml"
    p.write_text(text)
    return p


def test_all_five_boards_load_for_both_backends() -> None:
    assert len(load_boards(list(SIM_BOARDS), "sim")) == 5
    assert len(load_boards(list(SIM_BOARDS), "linux")) == 5
    nodes = sorted(n for b in load_boards(list(SIM_BOARDS), "sim") for n in b.nodes)
    assert nodes == ["front", "nav", "power", "rear", "vehicle"]


def test_duplicate_address_rejected(tmp_path: Path) -> None:
    text = GOOD + GOOD[GOOD.index("[[devices]]"):].replace('name = "bmp280"', 'name = "b2"')
    with pytest.raises(BoardFileError) as exc:
        load_board_file(_write(tmp_path, text), set(driver_classes()))
    msg = str(exc.value)
    assert "board.toml" in msg and "devices[1].address" in msg and "0x76" in msg


def test_unknown_compatible_rejected(tmp_path: Path) -> None:
    p = _write(tmp_path, GOOD.replace("bosch,bmp280", "acme,nothing"))
    with pytest.raises(BoardFileError) as exc:
        load_board_file(p, set(driver_classes()))
    assert "devices[0].compatible" in str(exc.value) and "acme,nothing" in str(exc.value)


def test_sim_device_without_model_rejected(tmp_path: Path) -> None:
    p = _write(tmp_path, GOOD)
    with pytest.raises(BoardFileError) as exc:
        load_board_file(p, set(driver_classes()), model_compatibles=set())
    assert "no simulation model" in str(exc.value) and "bosch,bmp280" in str(exc.value)


@pytest.mark.parametrize("text, needle", [
    (GOOD.replace('bus = "i2c0"', 'bus = "i2c9"'), "unknown bus 'i2c9'"),
    (GOOD.replace('nodes = ["front"]', 'nodes = ["tail"]'), "nodes.0"),
    (GOOD.replace("address = 0x76", "address = 0x99"), "address"),
    (GOOD + "\nbogus = 1\n", "bogus"),
    ("board = [", "not valid TOML"),
])
def test_bad_fields_named(tmp_path: Path, text: str, needle: str) -> None:
    with pytest.raises(BoardFileError) as exc:
        load_board_file(_write(tmp_path, text), set(driver_classes()))
    assert needle in str(exc.value)


def test_missing_board_file() -> None:
    with pytest.raises(BoardFileError, match="no such board file"):
        load_board_file("/nonexistent/x.toml")


def test_sim_assembly_wires_every_device_to_a_model() -> None:
    asm = build_sim(seed=1)
    devices = {f"{n.name}.{d}" for n in asm.nodes for d in n.devices}
    assert devices == set(asm.sim.models)
    assert board_path("bbb_nav").exists()
