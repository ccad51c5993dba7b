"""Bad input is refused before the first tick: exit 2, one bounded line naming the file,
the field and the value, and nothing left on disk (an existing ``.partial`` untouched)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from harness import cli

BASE = "name: bad\nduration_s: 20\n"


def fault(kind: str, target: str, params: str = "{}", at_s: str = "5") -> str:
    return f"faults:\n  - {{at_s: {at_s}, kind: {kind}, target: '{target}', params: {params}}}\n"


CASES = {
    # a misspelled param was ignored and its default used
    "param_typo": (fault("cell_internal_short", "hv:40", "{resistence_ohm: 0.05}"),
                   "resistence_ohm", "Extra inputs are not permitted"),
    "param_nan": (fault("cell_internal_short", "hv:40", "{resistance_ohm: .nan}"),
                  "resistance_ohm", "finite number"),
    "param_wrong_type": (fault("pressure_loss", "env:cabin_pressure_pa",
                               "{rate_pa_per_s: fast}"), "rate_pa_per_s", "'fast'"),
    "negative_leak": (fault("pressure_loss", "env:cabin_pressure_pa",
                            "{rate_pa_per_s: -20000, floor_pa: -5}"), "rate_pa_per_s",
                      "greater than 0"),
    "param_on_a_kind_without_params": (fault("sensor_dead", "rear.bmp280", "{duration_s: 1}"),
                                       "duration_s", "Extra inputs"),
    "probability_above_one": (fault("can_frame_loss", "can0", "{probability: 1.5}"),
                              "probability", "less than or equal to 1"),
    "babbler_id": (fault("can_babbler", "can0", "{id: 0x800}"), "id", "2047"),
    "heat_on_env": (fault("over_temperature", "env:cabin_temp_c", "{heat_w: 10}"),
                    "faults.0.params", "heat_w is for hv:<cell>"),
    "at_s_inf": (fault("sensor_dead", "rear.bmp280", at_s=".inf"), "at_s", "finite number"),
    "fault_after_the_end": (fault("sensor_dead", "rear.bmp280", at_s="25"), "faults.0.at_s",
                            "past the end of the run"),
    "fault_at_the_end": (fault("sensor_dead", "rear.bmp280", at_s="20"), "faults.0.at_s",
                         "past the end of the run"),
    "launch_inf": ("profile: {launch_at_s: .inf}\n", "launch_at_s", "finite number"),
    "launch_after_the_end": ("profile: {launch_at_s: 30}\n", "profile.launch_at_s",
                             "past the end of the run"),
    "stop_margin_inf": ("profile: {stop_margin_m: .inf}\n", "stop_margin_m", "finite number"),
    "stop_margin_off_the_track": ("track: {length_m: 500}\nprofile: {stop_margin_m: 600}\n",
                                  "profile.stop_margin_m", "not within the track"),
    "expect_nan": ("expect: {min_track_end_margin_m: .nan}\n", "min_track_end_margin_m",
                   "finite number"),
    "expect_inf": ("expect: {max_detection_latency_s: .inf}\n", "max_detection_latency_s",
                   "finite number"),
    "unknown_kind": (fault("lightning", "can0"), "faults.0", "lightning"),
}


def _run(tmp_path: Path, body: str, *extra: str) -> tuple[int, str, Path]:
    sc = tmp_path / "bad.yaml"
    sc.write_text(body)
    out = tmp_path / "out"
    rc = cli.main(["--scenario", str(sc), "--out", str(out), "--quiet", *extra])
    return rc, str(sc), out


def _one_line(capsys: pytest.CaptureFixture[str]) -> str:
    cap = capsys.readouterr()
    lines = cap.err.strip().splitlines()
    assert len(lines) == 1, cap.err
    assert "Traceback" not in cap.err and cap.out == ""
    assert len(lines[0]) < 1000
    return lines[0]


@pytest.mark.parametrize("case", sorted(CASES))
def test_refused_with_file_field_and_value(tmp_path: Path, case: str,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    body, field, needle = CASES[case]
    rc, path, out = _run(tmp_path, BASE + body)
    line = _one_line(capsys)
    assert rc == 2, line
    assert path in line and field in line and needle in line, line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.yaml"]  # nothing on disk


def test_duration_override_shorter_than_a_fault(tmp_path: Path,
                                                capsys: pytest.CaptureFixture[str]) -> None:
    rc, _path, _out = _run(tmp_path, BASE + fault("sensor_dead", "rear.bmp280", at_s="10"),
                           "--duration", "3")
    line = _one_line(capsys)
    assert rc == 2 and "--duration" in line and "faults.0.at_s" in line, line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.yaml"]


def test_yaml_alias_bomb_in_params_gives_a_short_line(tmp_path: Path,
                                                      capsys: pytest.CaptureFixture[str]
                                                      ) -> None:
    levels = ["a0: &a0 [x, x, x, x, x, x, x, x, x]"]
    for i in range(1, 9):
        levels.append(f"a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * 9) + "]")
    body = (BASE + "faults:\n  - at_s: 5\n    kind: pressure_loss\n"
            "    target: env:cabin_pressure_pa\n    params:\n"
            + "".join(f"      {x}\n" for x in levels) + "      rate_pa_per_s: *a8\n")
    assert len(body) < 1000
    rc, _path, _out = _run(tmp_path, body)
    line = _one_line(capsys)
    assert rc == 2 and "rate_pa_per_s" in line


def test_deep_nesting_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rc, path, _out = _run(tmp_path, "[" * 100_000)
    line = _one_line(capsys)
    assert rc == 2 and path in line


@pytest.mark.parametrize("body", ["\x00\x01\x02", "name: [unclosed", ": : :", "- a\n- b\n",
                                  "name: ok\nduration_s: {a: 1}\n", "12", "~"])
def test_malformed_files_never_give_a_traceback(tmp_path: Path, body: str,
                                                capsys: pytest.CaptureFixture[str]) -> None:
    rc, path, _out = _run(tmp_path, body)
    line = _one_line(capsys)
    assert rc == 2 and path in line


def test_huge_file_is_refused_unread(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rc, _path, _out = _run(tmp_path, BASE + "description: " + "x" * 300_000 + "\n")
    assert rc == 2 and "at most" in _one_line(capsys)


@pytest.mark.skipif(os.geteuid() == 0 and not Path("/proc/self").exists(), reason="no /proc")
def test_unwritable_out_is_refused_before_the_run(tmp_path: Path,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    rc = cli.main(["--scenario", "smoke", "--out", "/proc/pod_run", "--quiet"])
    line = _one_line(capsys)
    assert rc == 2 and "/proc/pod_run.partial" in line and "cannot create" in line


def test_existing_partial_is_refused_and_kept(tmp_path: Path,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    partial = tmp_path / "sib.partial"
    partial.mkdir()
    (partial / "IMPORTANT.txt").write_text("mine")
    rc = cli.main(["--scenario", "smoke", "--out", str(tmp_path / "sib"), "--quiet"])
    line = _one_line(capsys)
    assert rc == 2 and "sib.partial exists" in line
    assert (partial / "IMPORTANT.txt").read_text() == "mine"
    assert not (tmp_path / "sib").exists()


def test_bad_fault_target_found_at_build_leaves_nothing(tmp_path: Path,
                                                        capsys: pytest.CaptureFixture[str]
                                                        ) -> None:
    rc, _path, out = _run(tmp_path, BASE + fault("sensor_dead", "front.bno055"))
    line = _one_line(capsys)
    assert rc == 2 and "front.bno055" in line
    assert not out.exists() and not out.with_name("out.partial").exists()


def test_junit_into_a_missing_directory(tmp_path: Path,
                                        capsys: pytest.CaptureFixture[str]) -> None:
    rc = cli.main(["--scenario", "smoke", "--out", str(tmp_path / "o"), "--junit",
                   str(tmp_path / "nope" / "j.xml")])
    assert rc == 2 and "--junit" in _one_line(capsys)
    assert not (tmp_path / "o").exists()


def test_every_fault_kind_has_a_params_schema() -> None:
    from harness.scenario import FAULT_KINDS, FAULT_PARAMS

    assert set(FAULT_PARAMS) == set(FAULT_KINDS)
    for kind, schema in FAULT_PARAMS.items():
        assert schema.model_config.get("extra") == "forbid", kind
        assert schema.model_config.get("allow_inf_nan") is False, kind


@pytest.mark.parametrize("content", [b"\xf3\x28\xa1 = 1", ("a = " + "[" * 100_000).encode(),
                                     b"[[devices]]\nname = 3\n", b"x" * 300_000])
def test_malformed_board_files_are_refused(tmp_path: Path, content: bytes,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    board = tmp_path / "b.toml"
    board.write_bytes(content)
    rc = cli.main(["--backend", "linux", "--board", str(board)])
    line = _one_line(capsys)
    assert rc == 2 and str(board) in line


# --- board files: a bad driver param is refused on every backend, naming the field ----------

def _board_dir(tmp_path: Path, old: str = "osrs_p = 4", new: str = "osrs_p = 3") -> Path:
    """The packaged board files, copied, with one param of the front board changed."""
    import shutil

    from boards.loader import BOARD_DIR

    d = tmp_path / "boards"
    d.mkdir()
    for p in BOARD_DIR.glob("*.toml"):
        shutil.copy(p, d / p.name)
    front = d / "sama5d27_front.toml"
    text = front.read_text()
    assert old in text
    front.write_text(text.replace(old, new, 1))
    return d


BAD_PARAMS = {
    "value": ("osrs_p = 4", "osrs_p = 3", "devices[0].params.osrs_p", "(value 3)"),
    "unknown_key": ("osrs_p = 4", "osrs_pressure = 4", "devices[0].params.osrs_pressure",
                    "Extra inputs"),
}


@pytest.mark.parametrize("case", sorted(BAD_PARAMS))
def test_sim_run_with_a_bad_board_param(tmp_path: Path, case: str,
                                        capsys: pytest.CaptureFixture[str]) -> None:
    old, new, field, why = BAD_PARAMS[case]
    d = _board_dir(tmp_path, old, new)
    out = tmp_path / "out"
    rc = cli.main(["--boards", str(d), "--scenario", "smoke", "--out", str(out), "--quiet"])
    line = _one_line(capsys)
    assert rc == 2, line
    assert str(d / "sama5d27_front.toml") in line and field in line and why in line
    assert not out.exists()


@pytest.mark.parametrize("case", sorted(BAD_PARAMS))
def test_linux_run_with_a_bad_board_param(tmp_path: Path, case: str,
                                          capsys: pytest.CaptureFixture[str]) -> None:
    """No hardware here: the field is named, not hidden behind "missing hardware"."""
    from boards import main as board_main

    old, new, field, why = BAD_PARAMS[case]
    bad = _board_dir(tmp_path, old, new) / "sama5d27_front.toml"
    for argv, run in ((["--backend", "linux", "--board", str(bad)], cli.main),
                      (["--board", str(bad)], board_main.main)):
        rc = run(argv)
        line = _one_line(capsys)
        assert rc == 2, line
        assert str(bad) in line and field in line and why in line
        assert "missing hardware" not in line


def test_boards_flag_checks(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rc = cli.main(["--boards", str(tmp_path / "none"), "--scenario", "smoke", "--quiet",
                   "--out", str(tmp_path / "o")])
    assert rc == 2 and "--boards" in _one_line(capsys)
    rc = cli.main(["--backend", "linux", "--board", "x.toml", "--boards", str(tmp_path)])
    assert rc == 2 and "--boards is for the sim backend" in _one_line(capsys)
    assert not (tmp_path / "o").exists()


# --- hil-run check -------------------------------------------------------------------------

def test_check_passes_the_packaged_boards(capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(["check"]) == 0
    cap = capsys.readouterr()
    lines = cap.out.strip().splitlines()
    assert cap.err == "" and len(lines) == 5 and all(ln.startswith("OK ") for ln in lines)
    assert any("sama5d27_power.toml" in ln and "overlay" in ln for ln in lines)


def test_check_names_the_bad_field(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    d = _board_dir(tmp_path)
    bad, good = d / "sama5d27_front.toml", d / "bbb_nav.toml"
    assert cli.main(["check", "--board", str(good), "--board", str(bad)]) == 2
    cap = capsys.readouterr()
    assert cap.out.startswith(f"OK {good}") and cap.out.count("\n") == 1
    err = cap.err.strip().splitlines()
    assert len(err) == 1 and "Traceback" not in cap.err
    assert err[0].startswith("hil-run check: error: ") and str(bad) in err[0]
    assert "devices[0].params.osrs_p" in err[0] and "(value 3)" in err[0]
    # the whole directory: four good boards, one bad
    assert cli.main(["check", "--boards", str(d)]) == 2
    cap = capsys.readouterr()
    assert cap.out.count("\nOK ") + cap.out.startswith("OK ") == 4
    assert "devices[0].params.osrs_p" in cap.err


def test_check_refuses_a_bad_overlay(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    d = _board_dir(tmp_path, "osrs_p = 4", "osrs_p = 8")
    (d / "sim").mkdir()
    (d / "sim" / "sama5d27_front.toml").write_text("[devices.bmp281]\nmodel = {}\n")
    assert cli.main(["check", "--board", str(d / "sama5d27_front.toml")]) == 2
    assert "devices.bmp281" in _one_line(capsys)
    assert cli.main(["check", "--boards", str(tmp_path / "nope")]) == 2
    assert "no such directory" in _one_line(capsys)
