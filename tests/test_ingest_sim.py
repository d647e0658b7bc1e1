"""Simulated logs through every format: ingest reproduces the canonical signals."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from clutchcal.ingest import read_log
from clutchcal.ingest.dbc import project_dbc_path
from clutchcal.ingest.writers import write_log
from clutchcal.signals import is_held

from test_ingest_can import QUANT

sim = pytest.importorskip("clutchcal.sim")


@pytest.fixture(scope="module")
def paper():
    if not hasattr(sim, "simulate"):
        pytest.skip("simulator not built yet")
    return sim.simulate("paper", seed=1, rate=100.0)


@pytest.mark.parametrize("ext", [".csv", ".parquet", ".log", ".blf", ".mcap",
                                 ".mcap:protobuf", ".mcap:ros2", ".mf4"])
def test_simulated_log_round_trips_within_quantization(tmp_path, paper, ext):
    if ext == ".mf4":
        pytest.importorskip("asammdf")
    ext, _, encoding = ext.partition(":")
    got = read_log(write_log(paper, tmp_path / f"paper{ext}", encoding=encoding or None))
    canonical = {n for n in paper.names}
    assert set(got.names) == canonical
    assert got.dt == pytest.approx(paper.dt)
    i = np.searchsorted(paper.time, got.time - 1e-9)
    np.testing.assert_allclose(paper.time[i], got.time, atol=1e-6)
    for n in paper.names:
        tol = 1e-9 + 1e-8 * np.abs(paper[n][i])  # CSV's %.9g
        if ext in (".log", ".blf"):
            tol = tol + (0.0 if is_held(n) else QUANT.get(n, 0.0) * 1.0001)
        err = np.abs(got[n] - paper[n][i])
        assert np.all(err <= tol), (n, float(np.max(err - tol)), int(np.argmax(err - tol)))


SAMPLES = Path(__file__).resolve().parents[1] / "sample_logs"


@pytest.mark.parametrize("name, cmap", [
    ("paper.log", "paper_can_map.toml"), ("paper.blf", "paper_can_map.toml"),
    ("paper.mcap", "paper_mcap_map.toml"), ("paper.mf4", "paper_mdf_map.toml")])
def test_sample_logs_with_their_maps(name, cmap):
    if not (SAMPLES / name).exists():
        pytest.skip(f"sample_logs/{name} not generated")
    if name.endswith(".mf4"):
        pytest.importorskip("asammdf")
    plain = read_log(SAMPLES / name)
    mapped = read_log(SAMPLES / name, channel_map=SAMPLES / cmap,
                      dbc=[project_dbc_path()] if name.endswith((".log", ".blf")) else ())
    assert set(mapped.names) == set(plain.names) and len(plain.names) >= 20
    np.testing.assert_array_equal(mapped.time, plain.time)
    for n in plain.names:
        np.testing.assert_array_equal(mapped[n], plain[n], err_msg=n)
