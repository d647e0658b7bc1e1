"""A real recording: the CANedge OBD2 MDF4 sample in ../shared/reference/mdf (MIT, see its
README), read end to end: raw CAN bus logging decoded with the project's OBD2 DBC into
engine speed and torque, through ``read_log`` and ``clutchcal channels``. Skipped when
../shared is absent."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from conftest import SHARED

from clutchcal.cli import main
from clutchcal.ingest import read_log, read_sources

#: ../shared beside the checkout (conftest.SHARED), or beside the worktrees' folder
MDF_DIR = next((p for p in (SHARED, Path(__file__).resolve().parents[4] / "shared")
                if p.exists()), SHARED) / "reference" / "mdf"
LOG = MDF_DIR / "obd2_canedge_sample.mf4"
DBC = MDF_DIR / "obd2_mode01.dbc"

pytestmark = [
    pytest.mark.skipif(not LOG.exists(), reason="../shared/reference/mdf is not present"),
    pytest.mark.filterwarnings("ignore::DeprecationWarning"),
]

#: the log has the percent torque (PID 0x62) but not the reference torque (PID 0x63):
#: the map assumes one, as a user of this car would have to
REFERENCE_TORQUE_NM = 250.0
MAP = {"signals": {
    "engine_speed": {"source": "OBD2_ECM.EngineRPM", "unit": "rpm"},
    "engine_torque_nominal": {"expr": f"OBD2_ECM.ActualEngPercentTorque * "
                                      f"{REFERENCE_TORQUE_NM} / 100", "unit": "N*m"},
    "vehicle_speed": {"source": "OBD2_ECM.VehicleSpeed", "unit": "km/h"}}}


def test_obd2_mdf_sources():
    pytest.importorskip("asammdf")
    src = read_sources(LOG, dbc=[DBC])
    assert src.meta["format"] == "mdf" and src.meta["buses"] == ["can1", "can2"]
    rpm = src.series["can1.OBD2_ECM.EngineRPM"]
    tq = src.series["can1.OBD2_ECM.ActualEngPercentTorque"]
    assert rpm.unit == "rpm" and tq.unit == "%"
    # ~45 s polled about twice a second, an idling-to-driving petrol engine
    assert 80 <= rpm.values.shape[0] <= 100 and 80 <= tq.values.shape[0] <= 100
    assert 700 < rpm.values.min() and rpm.values.max() < 7000
    assert 0 <= tq.values.min() and tq.values.max() <= 100
    assert 40 < rpm.time[-1] - rpm.time[0] < 50
    # the file's time base (the logger's seconds since its start), not shifted to 0
    assert rpm.time[0] > 2000
    assert src.aliases["OBD2_ECM.EngineRPM"] == "can1.OBD2_ECM.EngineRPM"


def test_obd2_mdf_read_log_gives_engine_speed_and_torque():
    pytest.importorskip("asammdf")
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a clean read: nothing to warn about
        log = read_log(LOG, dbc=[DBC], channel_map=MAP)
    assert set(log.signals) == {"engine_speed", "engine_torque_nominal", "vehicle_speed"}
    assert log.meta["raster_s"] == pytest.approx(0.5, abs=0.01)
    src = read_sources(LOG, dbc=[DBC])
    rpm = src.series["can1.OBD2_ECM.EngineRPM"]

    def last(s):  # each PID's latest response at or before each sample (held)
        return s.values[np.clip(np.searchsorted(s.time, log.time + 1e-3 * log.dt,
                                                side="right") - 1, 0, None)]

    np.testing.assert_allclose(log["engine_speed"], last(rpm) * np.pi / 30, rtol=1e-12)
    pct = src.series["can1.OBD2_ECM.ActualEngPercentTorque"]
    np.testing.assert_allclose(log["engine_torque_nominal"],
                               last(pct) * REFERENCE_TORQUE_NM / 100, rtol=1e-12)
    # and each PID keeps its own response times
    np.testing.assert_allclose(log.updates["engine_speed"],
                               rpm.time[rpm.time <= log.time[-1] + 1e-9])


def test_obd2_mdf_channels_cli(tmp_path):
    pytest.importorskip("asammdf")
    r = CliRunner().invoke(main, ["channels", str(LOG), "--dbc", str(DBC)])
    assert r.exit_code == 0, r.output
    assert "can1.OBD2_ECM.EngineRPM" in r.output and "rpm" in r.output
    cmap = tmp_path / "obd2.toml"
    cmap.write_text('[signals.engine_speed]\nsource = "OBD2_ECM.EngineRPM"\nunit = "rpm"\n'
                    '[signals.engine_torque_nominal]\n'
                    f'expr = "OBD2_ECM.ActualEngPercentTorque * {REFERENCE_TORQUE_NM} / 100"\n'
                    'unit = "N*m"\n')
    r = CliRunner().invoke(main, ["channels", str(LOG), "--dbc", str(DBC), "--map", str(cmap)])
    assert r.exit_code == 0, r.output
    assert "engine_speed           <- OBD2_ECM.EngineRPM" in r.output
    assert "engine_torque_nominal  <- OBD2_ECM.ActualEngPercentTorque" in r.output
    # percent is not a torque: the unit check refuses it, as estimate does
    cmap.write_text('[signals.engine_torque_nominal]\n'
                    'source = "OBD2_ECM.ActualEngPercentTorque"\n')
    r = CliRunner().invoke(main, ["channels", str(LOG), "--dbc", str(DBC), "--map", str(cmap)])
    assert r.exit_code == 2 and "unit '%' (dimensionless) cannot become N*m" in r.output
