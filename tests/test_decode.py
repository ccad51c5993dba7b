"""``hil-run decode``: a BLF written here with known DBC frames decodes back to the signals
that were encoded; unknown identifiers and undecodable frames are counted, not raised;
garbage, a missing file and a truncated BLF exit 2 with one line and leave no CSV; a BLF
whose writer was killed before finalising it decodes the frames it holds."""

from __future__ import annotations

import csv
import shutil
import subprocess
import sys
import time
from pathlib import Path

import can
import pytest

from bus.dictionary import MessageDictionary
from harness import decode

WALL_START = 1_700_000_000.0  # a real start time in the header, as a run writes it

ENV = {"cabin_pressure_pa": 101325, "cabin_temp_c": 24.5, "ir_object_temp_c": 26.05,
       "ir_die_temp_c": 24.0, "bmp_health": 0, "tmp_health": 1}


def _frames() -> list[tuple[can.Message, str | None, dict]]:
    """(frame, DBC name or None, signals) in time order; times are simulated seconds."""
    d = MessageDictionary()
    out = []
    for k in range(20):
        sig = {**ENV, "cabin_pressure_pa": 101325 - 100 * k, "counter": k % 16}
        m = d.encode("FRONT_ENV", sig)
        m.timestamp = 0.1 * k + 0.000138
        out.append((m, "FRONT_ENV", sig))
        brake = {"brake_cmd": k % 3, "path": k % 4, "counter": k}
        m = d.encode("VC_BRAKE_CMD", brake)
        m.timestamp = 0.1 * k + 0.05
        out.append((m, "VC_BRAKE_CMD", brake))
    # an identifier the DBC does not know, and a known one with the wrong length
    out.append((can.Message(timestamp=2.5, arbitration_id=0x7AB, data=b"\x01\x02",
                            is_extended_id=False), None, {}))
    out.append((can.Message(timestamp=2.6, arbitration_id=0x101, data=b"\x00\x01",
                            is_extended_id=False), "FRONT_ENV", {}))
    # an extended frame whose 29-bit id equals a standard message's: not that message
    out.append((can.Message(timestamp=2.7, arbitration_id=0x020, data=b"\x00\x00",
                            is_extended_id=True), None, {}))
    return out


def _write_blf(path: Path, frames: list[can.Message], finalise: bool = True) -> None:
    """As a run writes it: objects on simulated time from 0, the header's start and stop
    set to the wall clock when the file is closed."""
    w = can.BLFWriter(str(path))
    w.start_timestamp = 0.0
    for m in frames:
        w.on_message_received(m)
    if finalise:
        w.start_timestamp = WALL_START
        w.stop_timestamp = WALL_START + 3.0
        w.stop()
        return
    w._flush()  # the run loop's flush: whole containers on disk, header not final
    w.file.flush()
    killed = path.with_name("killed.blf")
    shutil.copyfile(path, killed)  # what a kill -9 leaves
    w.stop()
    killed.replace(path)


def _read(path: Path) -> tuple[list[str], list[dict[str, str]]]:
    with path.open(newline="") as fh:
        rows = list(csv.reader(fh))
    return rows[0], [dict(zip(rows[0], r, strict=True)) for r in rows[1:]]


@pytest.fixture
def blf(tmp_path: Path) -> tuple[Path, list[tuple[can.Message, str | None, dict]]]:
    frames = _frames()
    path = tmp_path / "can.blf"
    _write_blf(path, [f for f, _n, _s in frames])
    return path, frames


def _assert_round_trip(rows: list[dict[str, str]],
                       frames: list[tuple[can.Message, str | None, dict]]) -> None:
    assert len(rows) == len(frames)
    for row, (m, name, sig) in zip(rows, frames, strict=True):
        assert float(row["t_s"]) == pytest.approx(m.timestamp, abs=1e-6)
        width = 8 if m.is_extended_id else 3
        assert row["id"] == f"0x{m.arbitration_id:0{width}X}"
        assert row["name"] == (name or "")
        for k, v in sig.items():
            assert float(row[f"{name}.{k}"]) == pytest.approx(v, abs=1e-9), (name, k)
        # every other signal column is empty
        filled = {c for c, v in row.items() if v and "." in c}
        assert filled == {f"{name}.{k}" for k in sig}


def test_round_trip_of_known_frames(blf, capsys: pytest.CaptureFixture[str]) -> None:
    path, frames = blf
    out = path.with_name("signals.csv")
    assert decode.main([str(path), "--out", str(out)]) == 0
    header, rows = _read(out)
    assert header[:3] == ["t_s", "id", "name"]
    d = MessageDictionary()
    # one column per DBC signal, in DBC order, whatever the log holds
    assert header[3:] == [f"{m.name}.{s.name}" for m in sorted(
        d.db.messages, key=lambda m: (m.is_extended_frame, m.frame_id)) for s in m.signals]
    _assert_round_trip(rows, frames)
    err = capsys.readouterr().err
    assert "Traceback" not in err
    assert "43 frames, 40 decoded" in err
    assert "0x7AB x1" in err and "0x00000020 x1" in err  # unknown ids, counted
    assert "failed to decode: FRONT_ENV: 2 bytes, the DBC says 8 x1" in err
    assert not out.with_name(out.name + ".tmp").exists()


def test_default_output_beside_the_log_and_stdout(blf, capsys) -> None:
    path, frames = blf
    assert decode.main([str(path)]) == 0
    _header, rows = _read(path.with_suffix(".csv"))
    assert len(rows) == len(frames)
    capsys.readouterr()
    assert decode.main([str(path), "--out", "-"]) == 0
    assert len(capsys.readouterr().out.splitlines()) == 1 + len(frames)


def test_a_partial_blf_decodes_what_it_holds(tmp_path: Path, capsys) -> None:
    frames = _frames()
    path = tmp_path / "can.blf"
    _write_blf(path, [f for f, _n, _s in frames], finalise=False)
    reader = can.BLFReader(str(path))
    assert reader.file_size == 144 and reader.object_count == 0  # the header was never final
    reader.stop()
    out = tmp_path / "partial.csv"
    assert decode.main([str(path), "--out", str(out)]) == 0
    _header, rows = _read(out)
    _assert_round_trip(rows, frames)  # times from 0: the header start was never written
    err = capsys.readouterr().err
    assert "was not finalised" in err and "Traceback" not in err


def test_other_log_formats_by_suffix(blf, tmp_path: Path) -> None:
    path, frames = blf
    asc = tmp_path / "can.asc"
    with can.ASCWriter(str(asc)) as w:
        for m, _n, _s in frames:
            w.on_message_received(m)
    out = tmp_path / "asc.csv"
    assert decode.main([str(asc), "--out", str(out)]) == 0
    _header, rows = _read(out)
    assert [r["name"] for r in rows] == [n or "" for _m, n, _s in frames]
    assert float(rows[0]["t_s"]) == 0.0  # no start time in an ASC: from the first frame


@pytest.mark.parametrize("content, needle", [
    (b"", "empty file"),
    (b"\x00" * 4096, "not a BLF file"),
    (bytes(range(256)) * 8, "not a BLF file"),
    (b"LOGG" + b"\x00" * 60, "shorter than its 144-byte header"),
    (None, "no such file"),
])
def test_not_a_log_exits_2_with_one_line(tmp_path: Path, capsys, content: bytes | None,
                                         needle: str) -> None:
    path = tmp_path / "junk.blf"
    if content is not None:
        path.write_bytes(content)
    out = tmp_path / "out.csv"
    assert decode.main([str(path), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert needle in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert not out.exists() and not out.with_name("out.csv.tmp").exists()


def test_truncated_blf_exits_2(blf, tmp_path: Path, capsys) -> None:
    path, _frames = blf
    cut = tmp_path / "cut.blf"
    cut.write_bytes(path.read_bytes()[:400])
    assert decode.main([str(cut), "--out", str(tmp_path / "o.csv")]) == 2
    err = capsys.readouterr().err
    assert "truncated BLF: its header states" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "o.csv").exists()


def test_bad_dbc_and_unknown_suffix_exit_2(blf, tmp_path: Path, capsys) -> None:
    path, _frames = blf
    bad = tmp_path / "bad.dbc"
    bad.write_text("this is no DBC\n")
    assert decode.main([str(path), "--dbc", str(bad)]) == 2
    assert "not a usable DBC" in capsys.readouterr().err
    other = tmp_path / "log.xyz"
    other.write_bytes(b"x")
    assert decode.main([str(other)]) == 2
    assert "not a CAN log python-can reads" in capsys.readouterr().err


def test_hil_run_decode_dispatch(blf, tmp_path: Path) -> None:
    path, frames = blf
    out = tmp_path / "cli.csv"
    t0 = time.monotonic()
    r = subprocess.run([sys.executable, "-m", "harness.cli", "decode", str(path), "--out",
                        str(out)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert len(_read(out)[1]) == len(frames) and time.monotonic() - t0 < 60
    r = subprocess.run([sys.executable, "-m", "harness.cli", "decode", "--bogus"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "Traceback" not in r.stderr
