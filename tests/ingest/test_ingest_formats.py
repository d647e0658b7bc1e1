"""MCAP (JSON) and MDF4: round trips, damage, maps over nested fields, raw CAN in MDF."""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest

from clutchcal.errors import LogFormatError
from clutchcal.ingest import read_log, read_sources
from clutchcal.ingest.mcap_json import JsonDecoderFactory
from clutchcal.ingest.writers import write_log

from test_ingest_can import QUANT, can_log


def test_mcap_round_trip_exact(tmp_path):
    log = can_log(400)
    p = write_log(log, tmp_path / "x.mcap")
    got = read_log(p)
    assert got.meta["format"] == "mcap"
    assert set(got.names) == set(log.names)
    np.testing.assert_allclose(got.time, log.time, atol=1e-9)
    for n in log.names:
        np.testing.assert_allclose(got[n], log[n], rtol=1e-12, atol=1e-9, err_msg=n)
    src = read_sources(p)
    assert src.series["/clutchcal/chassis.brakes.brake_active"].flag
    assert "/clutchcal/powertrain.engine.engine_speed" in src.series


def test_mcap_truncated_reads_complete_messages(tmp_path):
    log = can_log(3000)
    p = write_log(log, tmp_path / "x.mcap")
    data = p.read_bytes()
    q = tmp_path / "t.mcap"
    q.write_bytes(data[:int(len(data) * 0.6)])
    with pytest.warns(UserWarning, match="damaged or truncated"):
        got = read_log(q)
    assert 0 < len(got) < len(log)
    np.testing.assert_allclose(got["engine_speed"], log["engine_speed"][:len(got)],
                               atol=1e-9)


def _write_foreign_mcap(path, n=200):
    from mcap.writer import Writer

    with open(path, "wb") as f:
        w = Writer(f)
        w.start()
        sid = w.register_schema("wheels", "jsonschema", b"{}")
        c1 = w.register_channel("/chassis/wheels", "json", sid)
        c2 = w.register_channel("/pt/engine", "json", sid)
        c3 = w.register_channel("/pt/state", "json", sid)
        for k in range(n):
            ns = k * 10_000_000
            w.add_message(c1, log_time=ns, publish_time=ns, data=json.dumps(
                {"fl_kph": 36.0, "fr_kph": 39.6, "status": "ok"}).encode())
            w.add_message(c2, log_time=ns + 1000, publish_time=ns, data=json.dumps(
                {"rpm": {"value": 3000.0}, "torque": {"pct": 40, "ref": 250}}).encode())
            w.add_message(c3, log_time=ns + 2000, publish_time=ns, data=json.dumps(
                {"abs": k >= 100, "lever": 7 if k < 50 else 3}).encode())
        w.finish()


def test_mcap_map_with_braces_nested_fields_and_bool_flags(tmp_path):
    p = tmp_path / "f.mcap"
    _write_foreign_mcap(p)
    cmap = {"signals": {
        "wheel_speed": {"expr": "({/chassis/wheels.fl_kph} + {/chassis/wheels.fr_kph}) / 2",
                        "unit": "km/h"},
        "engine_speed": {"source": "/pt/engine.rpm.value", "unit": "rpm"},
        "engine_torque_nominal": {"expr": "{/pt/engine.torque.pct} * "
                                          "{/pt/engine.torque.ref} / 100"},
        "abs_active": {"source": "{/pt/state.abs}"},
        "gear": {"source": "/pt/state.lever", "neutral": [7]}}}
    log = read_log(p, channel_map=cmap)
    np.testing.assert_allclose(log["wheel_speed"], 37.8 / 3.6 / 0.33)
    np.testing.assert_allclose(log["engine_speed"], 3000 * np.pi / 30)
    np.testing.assert_allclose(log["engine_torque_nominal"], 100.0)
    t = log.time
    # the time base is the wheels' own 10 ms raster (their phase, not the flag's 2 µs
    # later one); the flag, delivered 2 µs after a raster time, counts as at it (a
    # sample up to 1e-3 of a step after a raster time is at it)
    assert t[0] == pytest.approx(0.01, abs=1e-12)
    np.testing.assert_array_equal(log["abs_active"], (t + 1e-5 >= 1.0 + 2e-6).astype(float))
    assert set(log["gear"]) == {0.0, 3.0}


def test_mcap_decoder_factory():
    f = JsonDecoderFactory()
    assert f.decoder_for("protobuf", None) is None
    assert f.decoder_for("json", None)(b'{"a": 1}') == {"a": 1}


def test_mcap_bad_files(tmp_path):
    (tmp_path / "a.mcap").write_bytes(b"not an mcap at all")
    with pytest.raises(LogFormatError, match="not an MCAP"):
        read_log(tmp_path / "a.mcap")
    (tmp_path / "b.mcap").write_bytes(b"\x89MCAP0\r\n" + b"\x00" * 5)
    with pytest.raises(LogFormatError):
        read_log(tmp_path / "b.mcap")


try:
    import asammdf  # noqa: F401
    needs_mdf = pytest.mark.skipif(False, reason="")
except ImportError:  # the optional extra clutchcal[mdf]
    needs_mdf = pytest.mark.skip(reason="asammdf is not installed")


@needs_mdf
def test_mdf_round_trip_exact_with_units(tmp_path):
    log = can_log(400)
    p = write_log(log, tmp_path / "x.mf4")
    got = read_log(p)
    assert got.meta["format"] == "mdf"
    for n in log.names:
        np.testing.assert_allclose(got[n], log[n], rtol=1e-12, atol=1e-12, err_msg=n)
    assert read_sources(p).series["engine_speed"].unit == "rad/s"


@needs_mdf
def test_mdf_same_log_same_bytes_dated_by_the_log_not_the_clock(tmp_path, monkeypatch):
    import asammdf

    log = can_log(200)
    a = write_log(log, tmp_path / "a.mf4").read_bytes()
    monkeypatch.setattr("time.time", lambda: 2_000_000_000.0)  # another day
    b = write_log(log, tmp_path / "b.mf4").read_bytes()
    assert a == b
    mdf = asammdf.MDF(str(tmp_path / "a.mf4"))
    try:
        assert mdf.header.start_time.timestamp() == 0.0
        assert [f.time_stamp.timestamp() for f in mdf.file_history] == [0.0]
        assert "clutchcal" in mdf.file_history[0].comment
    finally:
        mdf.close()


@needs_mdf
def test_mdf_unit_mismatch_warns_naming_both(tmp_path):
    log = can_log(100)
    p = write_log(log, tmp_path / "x.mf4")
    cmap = {"signals": {"engine_speed": {"source": "engine_speed", "unit": "rpm"}}}
    with pytest.warns(UserWarning, match=r"engine_speed: the map says unit 'rpm' but "
                                         r"the log states 'rad/s'"):
        got = read_log(p, channel_map=cmap)
    np.testing.assert_allclose(got["engine_speed"], log["engine_speed"] * np.pi / 30)


@needs_mdf
def test_mdf_raw_can_bus_logging_decoded_with_dbc(tmp_path):
    import can

    from clutchcal.ingest.can_write import _messages, frames_from_log
    from clutchcal.ingest.dbc import load_dbc, project_dbc_path

    log = can_log(300)
    frames = frames_from_log(log, load_dbc([project_dbc_path()]), wheel_radius=0.33)
    p = tmp_path / "bus.mf4"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        w = can.MF4Writer(str(p))
        for m in _messages(frames):
            w.on_message_received(m)
        w.stop()
    got = read_log(p, dbc=[project_dbc_path()])
    assert got.meta["frames"] == len(frames)
    # decoded signals keep the file's time base: python-can's writer stores each frame
    # at its timestamp minus the wall clock when the writer started
    import asammdf
    with asammdf.MDF(str(p)) as mdf:
        origin = float(mdf.get("CAN_DataFrame.ID").timestamps[0]) - frames.time[0]
    assert got.meta["time_origin_s"] == 0.0 and abs(origin) > 1e8
    for n in ("engine_speed", "motor_torque", "wheel_speed", "flywheel_torque_raw"):
        truth = np.interp(got.time - origin, log.time, log[n])
        np.testing.assert_allclose(got[n], truth, atol=QUANT[n] * 1.001 + 1e-9, err_msg=n)


@needs_mdf
def test_mdf_damaged(tmp_path):
    (tmp_path / "x.mf4").write_bytes(b"MDF     4.10    " + b"\x00" * 100)
    with pytest.raises(LogFormatError, match="x.mf4"):
        read_log(tmp_path / "x.mf4")


@pytest.mark.parametrize("chunked, compression", [(False, "none"), (True, "none"),
                                                  (True, "lz4"), (True, "zstd")])
def test_mcap_walker_equals_mcap_reader(tmp_path, chunked, compression):
    from mcap.reader import make_reader
    from mcap.writer import CompressionType, Writer

    p = tmp_path / "w.mcap"
    rng = np.random.default_rng(3)
    vals = rng.normal(size=500)
    with open(p, "wb") as f:
        w = Writer(f, use_chunking=chunked, chunk_size=2000,
                   compression=getattr(CompressionType, compression.upper()))
        w.start()
        sid = w.register_schema("s", "jsonschema", b"{}")
        cid = w.register_channel("/a/b", "json", sid)
        for i, v in enumerate(vals):
            w.add_message(cid, log_time=i * 10_000_000, publish_time=0,
                          data=json.dumps({"x": {"y": float(v)}, "k": i}).encode())
        w.finish()
    src = read_sources(p)
    with open(p, "rb") as f:
        ref = [(m.log_time, d["x"]["y"]) for _, _, m, d in make_reader(
            f, decoder_factories=[JsonDecoderFactory()]).iter_decoded_messages()]
    np.testing.assert_array_equal(src.series["/a/b.x.y"].values, [v for _, v in ref])
    np.testing.assert_allclose(src.series["/a/b.x.y"].time, [t * 1e-9 for t, _ in ref])
    np.testing.assert_array_equal(src.series["/a/b.k"].values, np.arange(500))


@pytest.mark.parametrize("kind", ["template", "changing string", "reordered keys",
                                  "missing key", "literals", "arrays and strings"])
def test_json_template_decoder_equals_general_reader(kind):
    from clutchcal.ingest.mcap_json import _decode_channel, decode_json_template

    rng = np.random.default_rng(11)
    msgs = []
    for i in range(300):
        m = {"a": {"x1": float(rng.normal()), "n": int(rng.integers(-5, 10**12))},
             "ok": bool(i % 3), "s": "same, [text]: {x}", "e": float(rng.normal()) * 1e-30}
        if kind == "changing string":
            m["s"] = f"v{i % 2}"
        if kind == "reordered keys" and i % 2:
            m = {"ok": m["ok"], "a": m["a"], "s": m["s"], "e": m["e"]}
        if kind == "missing key" and i == 7:
            del m["e"]
        if kind == "literals":
            m["z"] = None if i % 2 else 1.5
        if kind == "arrays and strings":
            m["arr"], m["objs"] = [1, 2, i], [{"q": 3}]
        msgs.append(json.dumps(m).encode())
    fast = decode_json_template(msgs)
    table, keep, bad = _decode_channel(msgs)
    if kind in ("changing string", "reordered keys", "missing key"):
        assert fast is None  # left to the general reader
        return
    assert fast is not None and bad == 0
    np.testing.assert_array_equal(fast.keep, keep)
    ref = {n: c.to_numpy(zero_copy_only=False).astype(float)
           for n, c in zip(table.column_names, table.columns)
           if str(c.type) in ("double", "int64", "bool")}
    assert set(fast.values) == set(ref)
    for n in ref:
        np.testing.assert_array_equal(fast.values[n], ref[n], err_msg=n)
    assert fast.flags == {"ok"}
