"""`benchd decode`: the JSON-lines contract, counters, bad and damaged files."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from benchd.cli import main
from drivers.codec_fogq import DTHETA_LSB, DV_LSB, FogqCodec
from drivers.codec_kvh import G, KvhFormatA
from drivers.crc import crc32_mpeg2

KEYS = ["seq", "t", "gyro", "accel", "temperature", "status"]
COUNTER_KEYS = ["frames", "crc_errors", "bytes_skipped", "resyncs", "gaps", "lost",
                "duplicates", "invalid", "reconnects"]


def decode(capsys, *args: str) -> tuple[int, list[dict], str]:
    rc = main(["decode", *args])
    out = capsys.readouterr()
    lines = [json.loads(x) for x in out.out.splitlines()]
    return rc, lines, out.err


def kvh_stream(n: int, first: int = 0, seed: int = 0) -> tuple[bytes, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    g = rng.normal(size=(n, 3)).astype(np.float32).astype(np.float64)
    a = rng.normal(size=(n, 3)).astype(np.float32).astype(np.float64) * G
    return KvhFormatA().encode(np.arange(first, first + n), g, a, 31.0, 0x77), g, a


def test_kvh_capture_with_damage_decodes_and_counts(tmp_path: Path, capsys):
    data, g, a = kvh_stream(600, first=250)
    frames = [data[i : i + 36] for i in range(0, len(data), 36)]
    bad = bytearray(frames[100])
    bad[12] ^= 0x10  # CRC error
    frames[100] = bytes(bad)
    del frames[200:203]  # 3 frames lost
    frames.insert(300, frames[299])  # duplicate of the (original) frame 302
    stream = b"\x00garbage" + b"".join(frames) + frames[0][:20]  # torn tail
    path = tmp_path / "cap.bin"
    path.write_bytes(stream)
    rc, lines, err = decode(capsys, str(path), "--format", "kvh1750", "--rate", "500")
    assert rc == 0 and err == ""
    samples, last = lines[:-1], lines[-1]
    assert all(list(s) == KEYS for s in samples)
    assert list(last) == ["counters"] and list(last["counters"]) == COUNTER_KEYS
    kept = [i for i in range(600) if i != 100 and not 200 <= i < 203]
    assert [s["seq"] for s in samples] == [250 + i for i in kept]
    assert [s["t"] for s in samples] == [i / 500 for i in kept]
    assert [s["gyro"] for s in samples] == [g[i].tolist() for i in kept]
    assert np.allclose([s["accel"] for s in samples], a[kept], rtol=1e-15, atol=0)
    assert {s["temperature"] for s in samples} == {31.0} and {s["status"] for s in samples} == {119}
    assert last["counters"] == {
        "frames": 597, "crc_errors": 1, "bytes_skipped": 8 + 36 + 20, "resyncs": 2,
        "gaps": 2, "lost": 4, "duplicates": 1, "invalid": 0, "reconnects": 0,
    }  # gaps: the CRC error (1 sample) and the deleted run (3 samples)


def test_fogq_decodes_increments_with_default_rate(tmp_path: Path, capsys):
    n = 50
    rng = np.random.default_rng(1)
    dth = np.rint(rng.normal(size=(n, 3)) * 1e-5 / DTHETA_LSB) * DTHETA_LSB
    dv = np.rint(rng.normal(size=(n, 3)) * 1e-3 / DV_LSB) * DV_LSB
    st = np.full(n, 0x77)
    st[7] = 0x8077
    data = FogqCodec().encode(np.arange(2**32 - 10, 2**32 + 40), dth, dv, 40.25, st)
    path = tmp_path / "fogq.raw"
    path.write_bytes(data)
    rc, lines, _ = decode(capsys, str(path), "--format", "fogq")
    assert rc == 0
    samples, counters = lines[:-1], lines[-1]["counters"]
    assert [s["seq"] for s in samples] == list(range(2**32 - 10, 2**32 + 40))
    assert samples[-1]["t"] == 49 / 2000.0
    assert [s["gyro"] for s in samples] == dth.tolist()
    assert [s["accel"] for s in samples] == dv.tolist()
    assert counters["invalid"] == 1 and counters["frames"] == n and counters["lost"] == 0


def test_empty_and_garbage_files_do_not_crash(tmp_path: Path, capsys):
    empty = tmp_path / "empty.bin"
    empty.write_bytes(b"")
    rc, lines, _ = decode(capsys, str(empty), "--format", "kvh1750")
    assert rc == 0 and lines == [{"counters": dict.fromkeys(COUNTER_KEYS, 0)}]
    junk = tmp_path / "junk.bin"
    junk.write_bytes(bytes(range(256)) * 40 + bytes.fromhex("FE81FF55") * 30)
    rc, lines, _ = decode(capsys, str(junk), "--format", "fogq")
    assert rc == 0 and len(lines) == 1
    assert lines[0]["counters"]["bytes_skipped"] == 256 * 40 + 120


def test_non_finite_values_are_written_as_null(tmp_path: Path, capsys):
    # A device can send NaN floats in a frame with a valid CRC; output stays strict JSON.
    fr = bytearray(KvhFormatA().encode([3], [[0.1, 0.2, 0.3]], [[0.0, 0.0, G]], 20.0, 0x77))
    fr[4:8] = np.array([np.nan], ">f4").tobytes()
    fr[32:36] = crc32_mpeg2(bytes(fr[:32])).to_bytes(4, "big")
    path = tmp_path / "nan.bin"
    path.write_bytes(bytes(fr))
    rc = main(["decode", str(path), "--format", "kvh1750"])
    text = capsys.readouterr().out
    assert rc == 0 and "NaN" not in text
    assert json.loads(text.splitlines()[0])["gyro"][0] is None


@pytest.mark.parametrize(
    "args, message",
    [
        (["{missing}", "--format", "kvh1750"], "cannot read"),
        (["{dir}", "--format", "kvh1750"], "cannot read"),
        (["{file}", "--format", "fogq", "--gyro", "delta"], "--gyro applies to kvh1750 only"),
        (["{file}", "--format", "kvh1750", "--rate", "-5"], "--rate must be a positive"),
    ],
)
def test_bad_input_exits_2_with_one_line_error(tmp_path: Path, capsys, args, message):
    f = tmp_path / "ok.bin"
    f.write_bytes(b"")
    subs = {"missing": str(tmp_path / "nope.bin"), "dir": str(tmp_path), "file": str(f)}
    rc = main(["decode", *[a.format(**subs) for a in args]])
    err = capsys.readouterr().err
    assert rc == 2
    assert message in err and len(err.strip().splitlines()) == 1


def test_unknown_format_is_a_usage_error(capsys):
    with pytest.raises(SystemExit) as ei:
        main(["decode", "x.bin", "--format", "kvh1775"])
    assert ei.value.code == 2
    assert "fogq" in capsys.readouterr().err


def test_console_entry_point_and_gyro_delta(tmp_path: Path):
    data, g, _ = kvh_stream(5)
    path = tmp_path / "d.bin"
    path.write_bytes(data)
    p = subprocess.run(
        [sys.executable, "-m", "benchd.cli", "decode", str(path), "--format", "kvh1750",
         "--gyro", "delta"],
        capture_output=True, text=True, timeout=60,
    )
    assert p.returncode == 0, p.stderr
    lines = [json.loads(x) for x in p.stdout.splitlines()]
    assert [x["gyro"] for x in lines[:-1]] == g.tolist()
    assert lines[-1]["counters"]["frames"] == 5
