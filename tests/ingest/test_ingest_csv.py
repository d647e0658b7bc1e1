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


def test_upsampling_interpolates_the_fastest_and_holds_the_slower():
    """``--rate`` above every source's rate: the fastest source is interpolated as
    before, a source slower than it held between its deliveries; both keep their
    instants."""
    t1, t2 = np.arange(0, 1.0001, 0.01), np.arange(0, 1.0001, 0.02)
    src = Sources({"engine_speed": Series(t1.copy(), t1),
                   "wheel_speed": Series(t2.copy(), t2)}, "r")
    with pytest.warns(UserWarning, match="upsampling"):
        log = build_log(src, rate=1000.0)
    np.testing.assert_allclose(log["engine_speed"], log.time, atol=1e-9)
    np.testing.assert_allclose(log["wheel_speed"],
                               np.floor(log.time / 0.02 + 1e-6) * 0.02, atol=1e-9)
    assert log.update_period("engine_speed") == pytest.approx(0.01)
    assert log.update_period("wheel_speed") == pytest.approx(0.02)
    assert log.fresh("wheel_speed").sum() == 51


def test_duplicate_and_backward_timestamps_warn_with_counts():
    t = np.array([0.0, 0.01, 0.02, 0.02, 0.04, 0.03, 0.05, 0.06])
    v = np.array([0.0, 1, 2, 99, 4, 3, 5, 6])
    src = Sources({"engine_speed": Series(v, t)}, "d")
    with pytest.warns(UserWarning, match=r"1 backward timestamp\(s\) sorted, "
                                         r"1 duplicate timestamp\(s\) dropped"):
        log = build_log(src)
    np.testing.assert_allclose(log.time, np.arange(7) * 0.01, atol=1e-12)
    np.testing.assert_allclose(log["engine_speed"], [0, 1, 2, 3, 4, 5, 6])


def test_flag_threshold_equals_invert_neutral(tmp_path):
    t = np.arange(6) * 0.01
    df = pd.DataFrame({"time": t, "press": [0, 1, 3, 5, 0.5, 2.6],
                       "state": [0, 1, 2, 3, 2, 0], "lever": [0, 1, 2, 7, 3, 7]})
    df.to_csv(tmp_path / "f.csv", index=False)
    m = {"signals": {"brake_active": {"source": "press", "threshold": 2.5},
                     "clutch1_engaged": {"source": "state", "equals": [2, 3]},
                     "clutch2_engaged": {"source": "state", "equals": 0, "invert": True},
                     "gear": {"source": "lever", "neutral": [7]}}}
    log = read_log(tmp_path / "f.csv", channel_map=m)
    assert log["brake_active"].tolist() == [0, 0, 1, 1, 0, 1]
    assert log["clutch1_engaged"].tolist() == [0, 0, 1, 1, 1, 0]
    assert log["clutch2_engaged"].tolist() == [0, 1, 1, 1, 1, 0]
    assert log["gear"].tolist() == [0, 1, 2, 0, 3, 0]


def test_time_column_guessed_and_converted(tmp_path):
    pd.DataFrame({"Time [ms]": [0, 10, 20, 30], "engine_speed": [1.0, 2, 3, 4]}) \
        .to_csv(tmp_path / "f.csv", index=False)
    log = read_log(tmp_path / "f.csv")
    np.testing.assert_allclose(log.time, [0, 0.01, 0.02, 0.03])


@pytest.mark.parametrize("content, match", [
    ("", "empty"),
    ("time,engine_speed\n", "empty"),
    ("a,b\nx,y\n", "no numeric columns"),
    ("x,engine_speed\n1,2\n3,4\n", "no time column"),
    ("time,foo\n0,1\n0.01,2\n", "no canonical signals"),
    # the unterminated row is skipped (a warning), which leaves one good row
    ('time,engine_speed\n0,1\n"unterminated\n', "too few samples"),
    ('time,engine_speed\n"unterminated\n', "no row has the header's number"),
])
def test_bad_csv_is_one_clean_error(tmp_path, content, match):
    p = tmp_path / "bad.csv"
    p.write_text(content)
    with pytest.raises(LogFormatError, match=match) as e:
        read_log(p)
    assert str(p) in e.value.line()


def test_missing_and_unsupported_files(tmp_path):
    with pytest.raises(LogFormatError, match="no such file"):
        read_log(tmp_path / "nope.csv")
    (tmp_path / "x.xyz").write_text("hello")
    with pytest.raises(LogFormatError, match="unsupported log format .xyz"):
        read_log(tmp_path / "x.xyz")
    with pytest.raises(LogFormatError, match="folder"):
        read_log(tmp_path)


def test_read_logs_one_per_path_and_errors_name_file(tmp_path):
    a = write_log(small_log(seed=1), tmp_path / "a.csv")
    b = write_log(small_log(seed=2), tmp_path / "b.parquet")
    logs = read_logs([a, b])
    assert [lg.source for lg in logs] == [str(a), str(b)]
    with pytest.raises(LogFormatError, match="c.csv"):
        read_logs([a, tmp_path / "c.csv"])


def test_channels_command(tmp_path):
    df = foreign_frame(small_log())
    df.to_csv(tmp_path / "f.csv", index=False)
    (tmp_path / "m.toml").write_text(FOREIGN_MAP.replace('"EmTq"', '"EmTrq"'))
    r = CliRunner().invoke(main, ["channels", str(tmp_path / "f.csv")])
    assert r.exit_code == 0, r.output
    assert "EngSpd" in r.output and "100.0" in r.output and "100%" in r.output
    assert "gear" in r.output
    r = CliRunner().invoke(main, ["channels", str(tmp_path / "f.csv"),
                                  "--map", str(tmp_path / "m.toml")])
    assert r.exit_code == 0, r.output
    assert "engine_speed" in r.output and "<- EngSpd" in r.output
    assert "motor_torque" in r.output and "MISSING: EmTrq" in r.output
    r = CliRunner().invoke(main, ["channels", str(tmp_path / "nope.csv")])
    assert r.exit_code == 2 and "Error:" in r.output and "no such file" in r.output


def _logs_equal(a: Log, b: Log) -> None:
    np.testing.assert_array_equal(a.time, b.time)
    assert a.names == b.names and a.segments == b.segments
    for k in a.names:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)
    assert {k: v for k, v in a.meta.items() if k != "dropped_columns"} == \
        {k: v for k, v in b.meta.items() if k != "dropped_columns"}


@pytest.mark.parametrize("case", ["plain", "text_unused", "text_used", "gap", "backward",
                                  "guessed_time", "leaf_named"])
def test_map_reads_only_used_columns_same_log(tmp_path, case):
    """read_log with a map converts only the columns it can use: the same Log as
    building from every column, whatever the other columns hold."""
    from clutchcal.ingest import read_sources
    from clutchcal.ingest.channel_map import as_channel_map

    n = 400
    t = np.arange(n) * 0.01
    rng = np.random.default_rng(3)
    df = pd.DataFrame({"t [s]": t, "EngSpd": 1000 + rng.normal(size=n),
                       "EmSpd": 900 + rng.normal(size=n), "unused": rng.normal(size=n),
                       "gear": np.where(t < 2, 2, 3), "note": ["x"] * n,
                       "bus.brake_active": (t > 1).astype(int)})
    cmap = {"signals": {"time": {"source": "t [s]", "unit": "s"},
                        "engine_speed": {"source": "EngSpd", "unit": "rpm"},
                        "motor_speed": {"expr": "EmSpd * 1", "unit": "rpm"}}}
    if case == "text_unused":
        df["unused"] = ["a"] * n
    if case == "text_used":
        df["EmSpd"] = ["a"] * n
    if case == "gap":
        df = df[(t < 1.5) | (t > 2.5)]
    if case == "backward":
        df = df.iloc[np.r_[0:100, 120:110:-1, 100:110, 121:n]]
    if case == "guessed_time":
        del cmap["signals"]["time"]
    if case == "leaf_named":
        df = df.rename(columns={"gear": "tcu.gear"})
    p = tmp_path / "x.csv"
    df.to_csv(p, index=False)
    cm = as_channel_map(cmap)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            ref = build_log(read_sources(p), cm)
        except ChannelMapError as e:
            with pytest.raises(ChannelMapError) as got:
                read_log(p, channel_map=cm)
            assert str(got.value) == str(e)
            return
        got = read_log(p, channel_map=cm)
    _logs_equal(got, ref)
    assert isinstance(got.meta["sha256"], str) and len(got.meta["sha256"]) == 64
    src = read_sources(p, channel_map=cm)
    assert "unused" not in src.series and "EngSpd" in src.series


def test_sha256_is_the_file_s_own(tmp_path):
    """meta["sha256"] is the hash of the file's bytes, with and without a map."""
    from clutchcal.ingest.canonical import file_sha256

    p = tmp_path / "h.csv"
    p.write_text("time,engine_speed\n0,1\n0.01,2\n0.02,3\n")
    want = file_sha256(p)
    assert read_log(p).meta["sha256"] == want
    assert read_log(p, channel_map={"signals": {"engine_speed": {"source": "engine_speed",
                                                               "unit": "rad/s"}}}
                    ).meta["sha256"] == want


def test_tab_separated_tsv(tmp_path):
    p = tmp_path / "t.tsv"
    p.write_text("time\tengine_speed\n0\t1\n0.01\t2\n0.02\t3\n")
    np.testing.assert_array_equal(read_log(p)["engine_speed"], [1.0, 2.0, 3.0])
