"""The Log container and canonical CSV/Parquet round trips."""

from __future__ import annotations

import numpy as np
import pytest

from clutchcal.errors import LogFormatError, MissingSignalsError, OutputExistsError
from clutchcal.ingest import read_canonical, write_canonical
from clutchcal.signals import SIGNALS, Log


def test_log_validates_time_and_lengths():
    with pytest.raises(LogFormatError, match="strictly increasing"):
        Log(np.array([0.0, 0.0, 1.0]), {})
    with pytest.raises(LogFormatError, match="has 2 samples"):
        Log(np.arange(3.0), {"engine_speed": np.zeros(2)})


def test_log_is_read_only_and_slices_segments():
    log = Log(np.arange(10.0), {"engine_speed": np.arange(10.0)}, segments=((0, 4), (6, 10)))
    with pytest.raises(ValueError):
        log["engine_speed"][0] = 1
    part = log.slice(2, 8)
    assert part.segments == ((0, 2), (4, 6))
    np.testing.assert_array_equal(part.time, np.arange(2.0, 8.0))


def test_require_lists_every_missing_signal():
    log = Log(np.arange(3.0), {"engine_speed": np.zeros(3)})
    with pytest.raises(MissingSignalsError) as e:
        log.require(["engine_speed", "motor_speed", "wheel_speed"], needed_by="reverse")
    assert e.value.missing == ("motor_speed", "wheel_speed")
    assert "needed by reverse" in str(e.value)


@pytest.mark.parametrize("ext", ["csv", "parquet"])
def test_canonical_round_trip(tmp_path, paper_log, ext):
    p = write_canonical(paper_log, tmp_path / f"log.{ext}")
    back = read_canonical(p)
    assert set(back.names) == set(paper_log.names)
    for k in paper_log.names:
        rtol = 1e-8 if ext == "csv" else 0  # %.9g in CSV, exact in Parquet
        np.testing.assert_allclose(back[k], paper_log[k], rtol=rtol, atol=1e-12)
    assert back.meta["sha256"] and back.meta["format"] == ext


def test_same_log_same_bytes_and_no_overwrite(tmp_path, paper_log):
    a = write_canonical(paper_log, tmp_path / "a.csv")
    b = write_canonical(paper_log, tmp_path / "b.csv")
    assert a.read_bytes() == b.read_bytes()
    with pytest.raises(OutputExistsError):
        write_canonical(paper_log, a)
    write_canonical(paper_log, a, force=True)


def test_canonical_names_are_the_design_table():
    assert list(SIGNALS)[:3] == ["time", "engine_speed", "motor_speed"]
    assert SIGNALS["gear"].kind == "enum" and SIGNALS["brake_active"].kind == "flag"
    assert SIGNALS["clutch_torque_true"].unit == "N*m"


def test_log_pickles_for_worker_processes(paper_log):
    import pickle

    back = pickle.loads(pickle.dumps(paper_log))
    assert back.source == paper_log.source and back.segments == paper_log.segments
    assert back.meta["truth"] == paper_log.meta["truth"]
    for k in paper_log.names:
        np.testing.assert_array_equal(back[k], paper_log[k])


def test_log_does_not_freeze_the_caller_s_arrays():
    t, x = np.arange(4.0), np.zeros(4)
    log = Log(t, {"engine_speed": x})
    x[0] = 1.0  # still the caller's to write
    t[0] = -1.0
    assert not log["engine_speed"].flags.writeable and not log.time.flags.writeable


def test_a_text_time_column_is_one_error_naming_the_column():
    import pandas as pd

    from clutchcal.errors import LogFormatError

    with pytest.raises(LogFormatError, match="'time' is not numeric"):
        Log.from_dataframe(pd.DataFrame({"time": ["a", "b"], "engine_speed": [1.0, 2.0]}))


def test_bus_update_instants_give_the_fresh_mask_and_period():
    """A 20 ms bus value on a 1 kHz raster, delivered 3 ms into each period: fresh at
    the first sample at or after each delivery, held samples are not fresh whatever
    their value (a repeat of the same value on schedule is still a delivery)."""
    t = np.arange(0, 0.2, 0.001)
    deliveries = np.arange(0.003, 0.2, 0.020)
    value = np.zeros_like(t)                      # constant: value changes tell nothing
    log = Log(t, {"wheel_speed": value}, updates={"wheel_speed": deliveries})
    fresh = log.fresh("wheel_speed")
    assert fresh.sum() == deliveries.size
    np.testing.assert_array_equal(np.flatnonzero(fresh), np.rint(deliveries / 0.001).astype(int))
    assert abs(log.update_period("wheel_speed") - 0.020) < 1e-12
    assert log.fresh("engine_speed") is None and log.update_period("wheel_speed2") is None
    # slicing keeps the deliveries the slice's samples hold, pickling keeps them all
    part = log.slice(50, 120)
    assert np.array_equal(np.flatnonzero(part.fresh("wheel_speed")),
                          np.flatnonzero(fresh[50:120]))
    import pickle

    again = pickle.loads(pickle.dumps(log))
    np.testing.assert_array_equal(again.updates["wheel_speed"], deliveries)
    # replacing a signal drops its (now unknown) delivery instants
    assert "wheel_speed" not in log.with_signals(wheel_speed=value + 1).updates


def test_update_instants_must_be_sorted():
    with pytest.raises(LogFormatError):
        Log(np.arange(3.0), {"x": np.zeros(3)}, updates={"x": np.array([1.0, 0.5])})

