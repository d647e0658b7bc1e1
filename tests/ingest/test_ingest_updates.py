"""Timing from the bus: every format gives back the instants at which each signal was
delivered (``Log.updates``), not the raster's (issue 19 item 2, issue 20 item 4).

A simulated log carries its true bus instants (the wheel speed every 20 ms, the engine
and motor signals every 10 ms, the flywheel sensor every 1 ms); written by clutchcal's
own writers, which emit each signal only at its deliveries, and read back, the
instants are the same within ``TIME_TOLERANCE``.
"""

from __future__ import annotations

import tomllib
import warnings
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from conftest import SHARED

from clutchcal.ingest import read_log, read_sources
from clutchcal.ingest.canonical import write_canonical
from clutchcal.ingest.writers import write_log
from clutchcal.signals import TIME_TOLERANCE, Log

sim = pytest.importorskip("clutchcal.sim")

FORMATS = [".log", ".asc", ".blf", ".trc", ".mcap", ".mcap:protobuf", ".mcap:ros2",
           ".mf4", ".csv:sparse", ".parquet:sparse"]


@pytest.fixture(scope="module")
def fast():
    """12 s of the paper drive on a 1 kHz raster: every delivery is on a sample."""
    log = sim.simulate("paper", seed=1, rate=1000.0)
    return log.slice(0, 12001)


def _write(log: Log, path, ext: str):
    suffix, _, how = ext.partition(":")
    p = path / f"x{suffix}"
    if how == "sparse":
        return write_canonical(log, p, sparse=True)
    return write_log(log, p, encoding=how or None)


def _same_instants(got: np.ndarray, want: np.ndarray, tol: float) -> None:
    assert got.shape == want.shape, (got.shape, want.shape)
    np.testing.assert_allclose(got, want, rtol=0, atol=tol)


@pytest.mark.parametrize("ext", FORMATS)
def test_every_format_gives_the_bus_instants_back(tmp_path, fast, ext):
    if ext == ".mf4":
        pytest.importorskip("asammdf")
    assert fast.update_period("wheel_speed") == pytest.approx(0.02)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        got = read_log(_write(fast, tmp_path, ext))
    assert got.dt == pytest.approx(0.001)
    # candump and ASC write µs, TRC 0.1 µs: every instant of the drive (k ms) is exact
    # (BLF stores whole nanoseconds, python-can truncates: 1 ns early at worst)
    tol = {".trc": 1e-7, ".blf": 2e-9}.get(ext, TIME_TOLERANCE)
    for name, want in fast.updates.items():
        assert name in got.updates, name
        _same_instants(got.updates[name], want, tol)
    # the wheel speed's period is the bus's 20 ms, on a 1 kHz raster
    assert got.update_period("wheel_speed") == pytest.approx(0.02, abs=1e-9)
    assert got.update_period("flywheel_torque_raw") == pytest.approx(0.001, abs=1e-9)
    fresh = got.fresh("wheel_speed")
    np.testing.assert_array_equal(fresh, fast.fresh("wheel_speed"))
    assert fresh.sum() == 601 and len(got) == 12001


@pytest.mark.parametrize("ext", [".log", ".mcap", ".mf4"])
def test_the_files_carry_each_signal_at_its_own_rate(tmp_path, fast, ext):
    """The writers emit the 20 ms wheel speed every 20 ms (before, the CAN writer sent
    it at its DBC cycle time, 10 ms, and MCAP and MDF4 at every raster sample)."""
    if ext == ".mf4":
        pytest.importorskip("asammdf")
    src = read_sources(_write(fast, tmp_path, ext))
    wheel = [s for k, s in src.series.items() if k.endswith("wheel_speed")
             and "vehicle" not in k]
    assert len(wheel) == 1
    assert np.median(np.diff(wheel[0].time)) == pytest.approx(0.02)
    assert wheel[0].time.shape[0] == 601
    eng = [s for k, s in src.series.items() if k.endswith(".engine_speed")
           or k == "engine_speed"]
    assert np.median(np.diff(eng[0].time)) == pytest.approx(0.01)


def test_a_dense_table_gives_no_instants(tmp_path, fast):
    """A dense CSV (every sample of every signal, as an exporter resamples) says
    nothing about the bus: no updates, the consumers fall back to the period rule."""
    got = read_log(write_log(fast, tmp_path / "d.csv"))
    assert dict(got.updates) == {}
    assert got.update_period("wheel_speed") is None and got.fresh("wheel_speed") is None
    got = read_log(write_log(fast, tmp_path / "d.parquet"))
    assert dict(got.updates) == {}


def test_an_expression_takes_the_union_of_its_sources_instants(tmp_path, fast):
    p = write_log(fast, tmp_path / "x.log")
    cmap = {"signals": {"wheel_speed": {
        "expr": "CC_WHL.wheel_speed + 0 * CC_EMS.engine_speed", "unit": "rad/s"}}}
    got = read_log(p, channel_map=cmap)
    want = np.union1d(fast.updates["wheel_speed"], fast.updates["engine_speed"])
    _same_instants(got.updates["wheel_speed"], want, TIME_TOLERANCE)
    assert got.update_period("wheel_speed") == pytest.approx(0.01)


def test_instants_survive_resampling_and_slicing(tmp_path, fast):
    p = write_log(fast, tmp_path / "x.mcap")
    got = read_log(p, rate=200.0)
    assert got.dt == pytest.approx(0.005)
    _same_instants(got.updates["wheel_speed"], fast.updates["wheel_speed"],
                   TIME_TOLERANCE)
    assert got.update_period("wheel_speed") == pytest.approx(0.02)
    # a 200 Hz raster: the 10 ms signals are fresh every other sample
    f = got.fresh("engine_speed")
    assert f[1:].sum() == pytest.approx((len(got) - 1) / 2, abs=1)
    part = got.slice(301, 801)  # 1.505-4.0 s
    u = part.updates["wheel_speed"]
    assert u[0] == pytest.approx(1.5) and u[-1] == pytest.approx(4.0)
    assert part.update_period("wheel_speed") == pytest.approx(0.02)


def test_a_log_at_100_hz_writes_the_fast_sensor_at_the_raster(tmp_path):
    """A delivery faster than the raster: the file carries the one each sample holds
    (the 1 kHz flywheel sensor of a 100 Hz log, every 10 ms), nothing invented."""
    log = sim.simulate("paper", seed=1, rate=100.0).slice(0, 501)
    got = read_log(write_log(log, tmp_path / "x.log"))
    assert got.update_period("flywheel_torque_raw") == pytest.approx(0.01)
    _same_instants(got.updates["wheel_speed"], log.updates["wheel_speed"][:251],
                   TIME_TOLERANCE)
    np.testing.assert_allclose(got["flywheel_torque_raw"], log["flywheel_torque_raw"],
                               atol=0.06)  # the DBC's step


def _truck_like(rate: float = 50.0, wheel_period: float = 0.1) -> Log:
    """A conventional-looking drive on a 50 Hz raster whose wheel speed arrives at
    10 Hz (the J1939 truck of issue 20: ``channels`` shows 10 Hz, the raster is 50 Hz):
    the simulated paper drive, its wheel speed held between 100 ms deliveries."""
    log = sim.simulate("paper", seed=3, rate=rate)
    u = np.arange(int(log.time[-1] / wheel_period + 1e-9) + 1) * wheel_period
    held = np.searchsorted(u, log.time + TIME_TOLERANCE, side="right") - 1
    at = np.searchsorted(log.time, u - TIME_TOLERANCE)
    wheels = {n: log[n][at[held]] for n in ("wheel_speed", "vehicle_speed")}
    updates = {**log.updates, "wheel_speed": u, "vehicle_speed": u}  # one message
    return Log(log.time, {**log.signals, **wheels}, dict(log.units),
               "truck-like", log.segments, log.meta, updates)


def test_calibrate_takes_the_wheel_speed_period_from_the_bus(tmp_path):
    """``calibrate`` on a candump whose wheel speed arrives at 10 Hz on a 50 Hz raster
    writes ``wheel_speed_period`` 0.1 s (it wrote 0.02, the raster, issue 20)."""
    from clutchcal.cli import main

    log = _truck_like()
    p = write_log(log, tmp_path / "truck.log")
    got = read_log(p)
    assert got.dt == pytest.approx(0.02)
    assert got.update_period("wheel_speed") == pytest.approx(0.1)
    out = tmp_path / "cal.toml"
    r = CliRunner().invoke(main, ["calibrate", str(p), "-o", str(out)])
    assert r.exit_code == 0, r.output
    cal = tomllib.loads(out.read_text())
    assert cal["observer"]["wheel_speed_period"] == pytest.approx(0.1, abs=1e-6)


#: ../shared beside the checkout (conftest.SHARED), or beside the worktrees' folder
_SHARED = next((p for p in (SHARED, Path(__file__).resolve().parents[4] / "shared")
                if p.exists()), SHARED)
OBD2 = _SHARED / "reference" / "mdf" / "obd2_canedge_sample.mf4"


@pytest.mark.skipif(not OBD2.exists(), reason="../shared/reference/mdf is not present")
def test_real_obd2_pids_get_their_own_2_hz_instants():
    """The CANedge OBD2 recording: each PID's instants are its response frames' times
    (~2 Hz, each PID at its own phase), whatever the raster."""
    pytest.importorskip("asammdf")
    dbc = OBD2.parent / "obd2_mode01.dbc"
    cmap = {"signals": {
        "engine_speed": {"source": "OBD2_ECM.EngineRPM", "unit": "rpm"},
        "vehicle_speed": {"source": "OBD2_ECM.VehicleSpeed", "unit": "km/h"}}}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        log = read_log(OBD2, dbc=[dbc], channel_map=cmap, rate=10.0)
        src = read_sources(OBD2, dbc=[dbc])
    for name, pid in (("engine_speed", "EngineRPM"), ("vehicle_speed", "VehicleSpeed")):
        t = src.series[f"can1.OBD2_ECM.{pid}"].time
        u = log.updates[name]
        assert u.shape[0] >= 85  # 44.5 s at 2 Hz
        assert 0.3 < log.update_period(name) < 0.7  # ~2 Hz, on a 10 Hz raster
        inside = t[(t >= u[0]) & (t <= u[-1])]
        np.testing.assert_allclose(u, inside, atol=TIME_TOLERANCE)
        assert log.fresh(name).mean() < 0.3
    assert not np.array_equal(log.updates["engine_speed"], log.updates["vehicle_speed"])
