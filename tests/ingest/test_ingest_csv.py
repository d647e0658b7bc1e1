"""CSV/Parquet with any column names, resampling, gaps, errors, ``clutchcal channels``."""

from __future__ import annotations

import dataclasses
import math
import warnings

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner

from clutchcal.cli import main
from clutchcal.errors import ChannelMapError, LogFormatError
from clutchcal.batch import read_logs
from clutchcal.ingest import build_log, read_log
from clutchcal.ingest.sources import Series, Sources
from clutchcal.ingest.writers import write_log
from clutchcal.params import default_params
from clutchcal.signals import Log

RPM = 60 / (2 * math.pi)

FOREIGN_MAP = '''
[signals.time]
source = "t [s]"
unit = "s"
[signals.engine_speed]
source = "EngSpd"
unit = "rpm"
[signals.motor_speed]
source = "EmSpd"
unit = "1/min"
[signals.wheel_speed]
expr = "(WhlFL + WhlFR) / 2"
unit = "km/h"
[signals.engine_torque_nominal]
source = "EngTq"
unit = "Nm"
[signals.motor_torque]
source = "EmTq"
unit = "N*m"
'''


def small_log(n: int = 500, rate: float = 100.0, seed: int = 0) -> Log:
    rng = np.random.default_rng(seed)
    t = np.arange(n) / rate
    return Log(t, {
        "engine_speed": 150 + 20 * np.sin(t) + rng.normal(0, 0.1, n),
        "motor_speed": 160 + 10 * np.cos(t),
        "wheel_speed": 30 + t,
        "engine_torque_nominal": 80 + 5 * rng.normal(size=n),
        "motor_torque": 40 * np.sin(2 * t),
        "gear": np.where(t < 2, 2.0, 3.0),
        "brake_active": (np.sin(3 * t) > 0.5).astype(float),
    }, source="small")


def foreign_frame(log: Log, radius: float = 0.33) -> pd.DataFrame:
    return pd.DataFrame({
        "t [s]": log.time, "EngSpd": log["engine_speed"] * RPM,
        "EmSpd": log["motor_speed"] * RPM, "WhlFL": log["wheel_speed"] * radius * 3.6,
        "WhlFR": log["wheel_speed"] * radius * 3.6, "EngTq": log["engine_torque_nominal"],
        "EmTq": log["motor_torque"], "gear": log["gear"],
        "brake_active": log["brake_active"], "comment": "x"})


@pytest.mark.parametrize("ext", [".csv", ".parquet"])
def test_foreign_table_through_map_equals_canonical(tmp_path, ext):
    log = small_log()
    p = tmp_path / f"f{ext}"
    df = foreign_frame(log)
    df.to_csv(p, index=False) if ext == ".csv" else df.to_parquet(p)
    (tmp_path / "m.toml").write_text(FOREIGN_MAP)
    got = read_log(p, channel_map=tmp_path / "m.toml")
    assert got.meta["format"] == ext[1:] and len(got.meta["sha256"]) == 64
    np.testing.assert_allclose(got.time, log.time, rtol=0, atol=1e-12)
    for name in log.names:
        np.testing.assert_allclose(got[name], log[name], rtol=1e-12, atol=1e-9,
                                   err_msg=name)
    assert got.segments == ((0, len(log)),)


@pytest.mark.parametrize("ext", [".csv", ".parquet"])
def test_canonical_round_trip(tmp_path, ext):
    log = small_log()
    p = write_log(log, tmp_path / f"c{ext}")
    got = read_log(p)
    np.testing.assert_allclose(got.time, log.time, rtol=0, atol=1e-12)
    for name in log.names:
        np.testing.assert_allclose(got[name], log[name], rtol=1e-8, err_msg=name)


def test_wheel_radius_from_params(tmp_path):
    log = small_log()
    df = foreign_frame(log, radius=0.30)
    df.to_csv(tmp_path / "f.csv", index=False)
    params = dataclasses.replace(default_params(), vehicle=dataclasses.replace(
        default_params().vehicle, wheel_radius=0.30))
    got = read_log(tmp_path / "f.csv", channel_map=_map(FOREIGN_MAP), params=params)
    np.testing.assert_allclose(got["wheel_speed"], log["wheel_speed"], rtol=1e-12)


def _map(text: str) -> dict:
    import tomllib
    return tomllib.loads(text)


def test_missing_source_names_signal_source_and_file(tmp_path):
    df = foreign_frame(small_log()).drop(columns=["EmSpd"])
    df.to_csv(tmp_path / "f.csv", index=False)
    (tmp_path / "m.toml").write_text(FOREIGN_MAP)
    with pytest.raises(ChannelMapError) as e:
        read_log(tmp_path / "f.csv", channel_map=tmp_path / "m.toml")
    line = e.value.line()
    assert "motor_speed" in line and "'EmSpd'" in line and "f.csv" in line
    assert "m.toml" in line


def test_gap_makes_segments_and_no_points_inside():
    t = np.concatenate([np.arange(0, 2, 0.01), np.arange(5, 7, 0.01)])
    src = Sources({"engine_speed": Series(np.ones_like(t), t),
                   "motor_speed": Series(2 * np.ones_like(t), t)}, "g")
    with pytest.warns(UserWarning, match="1 gap"):
        log = build_log(src)
    assert len(log.segments) == 2
    (a, b), (c, d) = log.segments
    assert b == c and log.time[b - 1] <= 2 and log.time[c] >= 5
    assert not np.any((log.time > 2) & (log.time < 5))


def test_gap_on_multi_rate_sources():
    # a 20 ms source with a hole of 0.5 s; a 10 ms source without
    t1 = np.arange(0, 4, 0.01)
    t2 = np.arange(0, 4, 0.02)
    t2 = t2[(t2 < 1.0) | (t2 > 1.5)]
    src = Sources({"engine_speed": Series(t1.copy(), t1),
                   "motor_speed": Series(t2 * 2, t2)}, "g")
    with pytest.warns(UserWarning, match="gap"):
        log = build_log(src)
    assert log.dt == pytest.approx(0.01)
    assert len(log.segments) == 2
    assert not np.any((log.time > 0.99) & (log.time < 1.5))
    # the 20 ms source is held between its deliveries (the value the bus last gave)
    held = 2 * np.floor(log.time / 0.02 + 1e-6) * 0.02
    np.testing.assert_allclose(log["motor_speed"], held, atol=1e-9)
    np.testing.assert_allclose(log.updates["motor_speed"], t2[t2 <= log.time[-1]])
    assert log.update_period("motor_speed") == pytest.approx(0.02)


def test_resampling_holds_slow_sources_and_flags():
    t_fast = np.arange(0, 1.0001, 0.01)
    t_slow = np.arange(0, 1.0001, 0.1)
    flag = (np.arange(t_slow.size) % 2).astype(float)
    src = Sources({"engine_speed": Series(10 * t_fast, t_fast),
                   "motor_speed": Series(10 * t_slow, t_slow),
                   "gear": Series(np.arange(t_slow.size, dtype=float), t_slow),
                   "brake_active": Series(flag * 7, t_slow)}, "r")
    log = build_log(src)
    assert len(log) == 101
    k = np.floor(log.time / 0.1 + 1e-9).astype(int)
    # a continuous source ten times slower than the fastest: held between deliveries
    np.testing.assert_allclose(log["motor_speed"], 10 * t_slow[k], atol=1e-9)
    np.testing.assert_allclose(log["engine_speed"], 10 * log.time, atol=1e-9)
    np.testing.assert_array_equal(log["gear"], k.astype(float))
    np.testing.assert_array_equal(log["brake_active"], flag[k])  # nonzero -> 1


def test_rate_option():
    t = np.arange(0, 1.0001, 0.01)
    log = build_log(Sources({"engine_speed": Series(t.copy(), t)}, "r"), rate=20.0)
    assert log.dt == pytest.approx(0.05)
    np.testing.assert_allclose(log["engine_speed"], log.time)


def test_upsampling_holds_sources_with_delivery_instants():
    """``--rate`` above every source's rate: a source with delivery instants (its own
    timestamps) is held between them, and keeps its instants."""
    t1, t2 = np.arange(0, 1.0001, 0.01), np.arange(0, 1.0001, 0.02)
    src = Sources({"engine_speed": Series(t1.copy(), t1),
                   "wheel_speed": Series(t2.copy(), t2)}, "r")
    with pytest.warns(UserWarning, match="upsampling"):
        log = build_log(src, rate=1000.0)
    np.testing.assert_allclose(log["engine_speed"],
                               np.floor(log.time / 0.01 + 1e-6) * 0.01, atol=1e-9)
    np.testing.assert_allclose(log["wheel_speed"],
                               np.floor(log.time / 0.02 + 1e-6) * 0.02, atol=1e-9)
    assert log.update_period("engine_speed") == pytest.approx(0.01)
    assert log.update_period("wheel_speed") == pytest.approx(0.02)
    assert log.fresh("wheel_speed").sum() == 51


def test_a_dense_table_is_interpolated():
    """A dense table's columns (no delivery instants) are interpolated linearly onto
    another raster, as before."""
    t = np.arange(0, 1.0001, 0.01)
    src = Sources({"time": Series(t), "engine_speed": Series(10 * t)}, "d")
    with pytest.warns(UserWarning, match="upsampling"):
        log = build_log(src, rate=1000.0)
    np.testing.assert_allclose(log["engine_speed"], 10 * log.time, atol=1e-9)
    assert dict(log.updates) == {}
