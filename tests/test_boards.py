"""Board files: the five shipped ones load; bad ones are refused naming file, field, value;
driver params are checked against each driver's ``Params`` and node params against each
node's ``Config`` when the file loads; simulation settings live in ``sim/`` overlays."""

from __future__ import annotations

import shutil
import tomllib
from pathlib import Path

import pytest

from boards.loader import (
    BOARD_DIR,
    NODE_ORDER,
    SIM_BOARDS,
    board_path,
    build_sim,
    load_boards,
    load_pod_layout,
    load_sim_boards,
    mount_sim,
)
from boards.schema import BoardFileError, load_board_file, load_sim_overlay
from drivers.base import DriverParams
from drivers.registry import driver_classes

GOOD = """
board = "t"
nodes = ["front"]
[[i2c]]
name = "i2c0"
device = "/dev/i2c-0"
[[devices]]
name = "bmp280"
poll_hz = 50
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
    (GOOD.replace('nodes = ["front"]', 'nodes = ["tail"]'), "nodes[0]"),
    (GOOD.replace("poll_hz = 50", "poll_hz = 0"), "devices[0].poll_hz"),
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


# --- driver and node params, checked when the file loads ---------------------------------

def _load_error(tmp_path: Path, text: str) -> str:
    with pytest.raises(BoardFileError) as exc:
        load_board_file(_write(tmp_path, text), set(driver_classes()))
    msg = str(exc.value)
    assert "\n" not in msg and len(msg) <= 800
    return msg


@pytest.mark.parametrize("params, needles", [
    # the review's case: a value not among the chip's oversampling codes
    ("{ osrs_p = 3 }", ["devices[0].params.osrs_p", "(value 3)", "0, 1, 2, 4, 8 or 16"]),
    # a misspelt key was silently ignored (its default used)
    ("{ osrs_pressure = 4 }", ["devices[0].params.osrs_pressure", "Extra inputs"]),
    ("{ mode = \"sleep\" }", ["devices[0].params.mode", "'sleep'"]),
    ("{ stuck_after = 0 }", ["devices[0].params.stuck_after", "(value 0)"]),
    # a check across fields names the params and the field in its text
    ("{ mode = \"normal\", t_sb_ms = 3.0 }", ["devices[0].params:", "t_sb_ms=3.0"]),
])
def test_bad_driver_params_are_refused_at_load(tmp_path: Path, params: str,
                                               needles: list[str]) -> None:
    msg = _load_error(tmp_path, GOOD + f"params = {params}\n")
    assert "board.toml" in msg and "bmp280" in msg
    for needle in needles:
        assert needle in msg, msg


BQ = GOOD.replace('name = "bmp280"', 'name = "bq_lv"').replace(
    "bosch,bmp280", "ti,bq76920").replace("0x76", "0x08")


@pytest.mark.parametrize("params, needle", [
    ("{ cells = 6 }", "cells 6: a ti,bq76920 has 5 inputs"),  # the class's variant decides
    ("{ ocd_delay_ms = 5 }", "ocd_delay_ms 5.0 below the shortest delay"),
    ("{ variant = \"bq76940\" }", "devices[0].params.variant"),  # one way: the compatible
    ("{ cc_sign = 0 }", "devices[0].params.cc_sign"),
])
def test_bq_params_are_checked_against_the_variant_and_tables(tmp_path: Path, params: str,
                                                              needle: str) -> None:
    assert needle in _load_error(tmp_path, BQ + f"params = {params}\n")


def test_good_params_load(tmp_path: Path) -> None:
    board = load_board_file(_write(tmp_path, GOOD + "params = { osrs_p = 16, filter = 4 }\n"),
                            set(driver_classes()))
    assert board.devices[0].params == {"osrs_p": 16, "filter": 4}


def test_node_params_are_checked_against_the_node_config(tmp_path: Path) -> None:
    msg = _load_error(tmp_path, GOOD + "\n[node.front]\nparams = { no_such_setting = 1 }\n")
    assert "board.toml" in msg and "node.front.params.no_such_setting" in msg


def test_every_driver_declares_strict_params_with_valid_defaults() -> None:
    for compatible, cls in driver_classes().items():
        assert cls.Params is not DriverParams and issubclass(cls.Params, DriverParams), compatible
        assert cls.Params.model_config.get("extra") == "forbid", compatible
        cls.validate_params({})  # every default passes the model's own checks


# --- simulation overlays ---------------------------------------------------------------

def test_model_table_in_a_deployable_board_file_is_refused(tmp_path: Path) -> None:
    msg = _load_error(tmp_path, GOOD + 'model = { pressure_source = "cabin_pressure_pa" }\n')
    assert "devices[0].model" in msg and str(tmp_path / "sim" / "board.toml") in msg
    assert "[devices.bmp280] model" in msg


def test_overlay_naming_a_device_the_board_lacks_is_refused(tmp_path: Path) -> None:
    board = load_board_file(_write(tmp_path, GOOD), set(driver_classes()))
    overlay = tmp_path / "overlay.toml"
    overlay.write_text('[devices.bmp281]\nmodel = { noise_pa = 1.0 }\n')
    with pytest.raises(BoardFileError) as exc:
        load_sim_overlay(overlay, board)
    assert str(overlay) in str(exc.value) and "devices.bmp281" in str(exc.value)
    overlay.write_text('[devices.bmp280]\nmodle = { noise_pa = 1.0 }\n')
    with pytest.raises(BoardFileError, match="devices.bmp280.modle"):
        load_sim_overlay(overlay, board)
    overlay.write_text('[devices.bmp280]\nmodel = { noise_pa = 1.0 }\n')
    assert load_sim_overlay(overlay, board).model_params("bmp280") == {"noise_pa": 1.0}


def test_packaged_board_files_hold_no_simulation_settings() -> None:
    for path in BOARD_DIR.glob("*.toml"):
        raw = tomllib.loads(path.read_text())
        assert all("model" not in d for d in raw.get("devices", [])), path
    overlays = {p.stem for p in (BOARD_DIR / "sim").glob("*.toml")} - {"pod"}
    assert overlays == {"sama5d27_front", "sama5d27_rear", "sama5d27_power"}
    loaded = load_sim_boards(list(SIM_BOARDS))
    models = {(b.board, d): o.model_params(d) for b, o in loaded for d in o.devices}
    assert models[("sama5d27_rear", "bmp280")]["pressure_source"] == "rear_internal_pressure_pa"
    assert models[("sama5d27_power", "bq_lv")] == {"cells": 4, "cell_source": "lv_slice"}


def test_pod_file_names_the_boards_and_the_node_order() -> None:
    layout = load_pod_layout()
    assert layout.boards == SIM_BOARDS and len(SIM_BOARDS) == 5
    assert sorted(NODE_ORDER, key=NODE_ORDER.__getitem__) == [
        "power", "rear", "front", "nav", "vehicle"]


# --- a board directory: what the simulation runs is what deploys -------------------------

def _copy_boards(tmp_path: Path) -> Path:
    d = tmp_path / "boards"
    d.mkdir()
    for p in BOARD_DIR.glob("*.toml"):
        shutil.copy(p, d / p.name)
    return d


def test_sim_builds_from_a_board_directory(tmp_path: Path) -> None:
    d = _copy_boards(tmp_path)
    front = d / "sama5d27_front.toml"
    front.write_text(front.read_text().replace(
        'params = { osrs_t = 1, osrs_p = 4, mode = "forced" }',
        'params = { osrs_t = 2, osrs_p = 16, mode = "forced" }', 1))
    asm = build_sim(seed=1, board_dir=d)
    bmp = next(n for n in asm.nodes if n.name == "front").devices["bmp280"]
    assert (bmp.osrs_t, bmp.osrs_p) == (2, 16)
    # no DIR/sim: the packaged overlays
    assert asm.sim.models["front.bmp280"].params["pressure_source"] == "cabin_pressure_pa"
    (d / "sim").mkdir()
    (d / "sim" / "sama5d27_front.toml").write_text(
        '[devices.bmp280]\nmodel = { pressure_source = "tube_pressure_pa" }\n')
    pod = mount_sim(1, board_dir=d)[0]
    assert pod.models["front.bmp280"].params == {"pressure_source": "tube_pressure_pa"}
    assert pod.models["front.tmp007"].params == {}  # that overlay replaces the packaged one


def test_a_bad_param_in_a_board_directory_fails_the_sim_build(tmp_path: Path) -> None:
    d = _copy_boards(tmp_path)
    front = d / "sama5d27_front.toml"
    front.write_text(front.read_text().replace("osrs_p = 4", "osrs_p = 3", 1))
    with pytest.raises(BoardFileError) as exc:
        build_sim(seed=1, board_dir=d)
    assert str(front) in str(exc.value) and "devices[0].params.osrs_p" in str(exc.value)


# --- the reference in docs/boards.md ----------------------------------------------------

DOC = Path(__file__).resolve().parent.parent / "docs" / "boards.md"
GENERATED_START = "checks it is current -->\n\n"
GENERATED_END = "<!-- end of the generated params -->"


def test_board_file_reference_lists_every_driver_param() -> None:
    from harness.check import params_reference

    text = DOC.read_text()
    section = text[text.index(GENERATED_START) + len(GENERATED_START):text.index(GENERATED_END)]
    assert section == params_reference(), (
        "docs/boards.md is out of date: replace its generated section with the output of "
        "`hil-run check --params-reference`")
    for compatible, cls in driver_classes().items():
        table = section[section.index(f"### `{compatible}`"):]
        table = table[:table.find("\n### ") if "\n### " in table else len(table)]
        for field in cls.Params.model_fields:
            assert f"| `{field}` |" in table, (compatible, field)
    for key in ("poll_hz", "`params`", "boards/sim/<board>.toml", "hil-run check",
                "--boards DIR", "[node.<n>]"):
        assert key in text, key


def test_a_driver_takes_a_params_instance_and_rechecks_it() -> None:
    from drivers.base import DriverError, DriverParamsError
    from drivers.bmp280 import Bmp280
    from drivers.brake_valve import BrakeValve

    drv = BrakeValve("bv", [], BrakeValve.Params(initial_state="applied"))
    assert drv.initial_state == "applied" and drv.p.initial_state == "applied"
    with pytest.raises(DriverParamsError, match="bv: params.osrs_t: Extra inputs"):
        BrakeValve("bv", [], Bmp280.Params())  # another driver's params
    assert issubclass(DriverParamsError, DriverError) and issubclass(DriverParamsError, ValueError)
    with pytest.raises(Exception, match="frozen"):
        drv.p.initial_state = "released"  # type: ignore[misc]
