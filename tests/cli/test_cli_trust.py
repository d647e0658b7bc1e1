"""``clutchcal estimate`` on logs it should not trust blindly (issue 20): no reference,
no parameter file, a raster too slow for the observers."""

from __future__ import annotations

import json

import numpy as np
import re

import pandas as pd
import pytest
from click.testing import CliRunner

from clutchcal.cli import main


def run(*args):
    return CliRunner().invoke(main, list(args))


@pytest.fixture(scope="module")
def paper_csv(tmp_path_factory):
    p = tmp_path_factory.mktemp("trust") / "p.csv"
    assert run("simulate", "-o", str(p)).exit_code == 0
    return p


def test_metrics_without_a_reference_exit_0(paper_csv, tmp_path):
    df = pd.read_csv(paper_csv).drop(columns=["clutch_torque_true", "flywheel_torque_raw"],
                                     errors="ignore")
    log = tmp_path / "noref.csv"
    df.to_csv(log, index=False)
    out, met = tmp_path / "e.csv", tmp_path / "m.json"
    r = run("estimate", str(log), "-o", str(out), "--metrics", str(met))
    assert r.exit_code == 0, r.output
    m = json.loads(met.read_text())
    assert m["reference"] is None and "rms_nm" not in m
    assert set(m["health"]) >= {"forward", "kalman", "smoother"}
    assert m["coverage_pct"] == {}
    assert "left_out" in m and m["window"]["samples"] > 0
    # no --params, no params.toml beside it: the built-in car, said and doubtful
    assert "built-in simulated P2 car" in r.stderr
    assert m["parameters"] == "built-in simulated vehicle"
    assert m["health"]["forward"]["verdict"] == "doubtful"
    assert "--params" in m["health"]["forward"]["reasons"][0]
    assert "kalman_std" in pd.read_csv(out, nrows=1).columns


def test_builtin_scenario_is_ok_with_coverage(tmp_path):
    met = tmp_path / "m.json"
    r = run("estimate", "-o", str(tmp_path / "e.csv"), "--metrics", str(met))
    assert r.exit_code == 0, r.output
    m = json.loads(met.read_text())
    assert {k: v["verdict"] for k, v in m["health"].items()} == {
        k: "ok" for k in m["health"]}
    assert set(m["coverage_pct"]) == {"kalman", "smoother"}
    assert set(m["coverage_by_regime_pct"]["kalman"]) >= {"engagement", "cruise"}


def test_a_2hz_log_runs_only_the_static_rows(paper_csv, tmp_path):
    df = pd.read_csv(paper_csv).iloc[::50]            # 100 Hz -> 2 Hz
    log = tmp_path / "slow.csv"
    df.to_csv(log, index=False)
    out, met = tmp_path / "e.csv", tmp_path / "m.json"
    r = run("estimate", str(log), "-o", str(out), "--metrics", str(met))
    assert r.exit_code == 0, r.output
    cols = set(pd.read_csv(out, nrows=1).columns)
    assert {"nominal_raw", "nominal_scaled"} <= cols
    assert not cols & {"forward", "reverse", "combined", "kalman", "smoother"}
    m = json.loads(met.read_text())
    assert "raster is 2 Hz" in m["left_out"]["forward"]
    r = run("estimate", str(log), "--only", "forward", "-o", str(tmp_path / "f.csv"))
    assert r.exit_code == 2 and "forward cannot run on this log" in r.stderr
    assert not (tmp_path / "f.csv").exists()


def _bench_health():
    """benchmarks/bench_health.py, where the truck-like stand-in is defined once."""
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[2] / "benchmarks" / "bench_health.py"
    spec = importlib.util.spec_from_file_location("bench_health", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def truck(tmp_path_factory):
    """The truck-like stand-in (issue 20) as a user has it: a CSV at 50 Hz, motor
    speed = input-shaft speed, motor torque 0, the wheel speed at 10 Hz, no clutch
    states, and its own parameter file."""
    from pathlib import Path

    from clutchcal.sim import simulate

    d = tmp_path_factory.mktemp("truck")
    log = _bench_health().truck_stand_in(simulate("paper", seed=1, rate=50))
    pd.DataFrame({"time": log.time, **log.signals}).to_csv(d / "truck.csv", index=False)
    src = Path(__file__).resolve().parents[2] / "sample_logs" / "params.toml"
    (d / "truck.toml").write_text(src.read_text())
    return d / "truck.csv", d / "truck.toml"


def test_the_truck_stand_in_kalman_rows_are_marked(truck, tmp_path):
    """The truck-like stand-in (motor torque 0 from the map, motor speed = input-shaft
    speed, a 10 Hz wheel speed): the engine-side-only defect fixed
    (kalman.modes.speeds_coupled), the Kalman rows use the wheel speed and follow the
    forward observer on the engine side (before: 100 % engine side alone, 20.6 against
    ~200 N m, 32 % of the wheel speeds gated); they are doubtful, with the reason that
    the motor torque is the map's constant; the engine side is sound."""
    log, params = truck
    met = tmp_path / "m.json"
    r = run("estimate", str(log), "--params", str(params), "-o", str(tmp_path / "e.csv"),
            "--metrics", str(met))
    assert r.exit_code == 0, r.output
    h = json.loads(met.read_text())["health"]
    for k in ("kalman", "smoother"):
        assert h[k]["verdict"] == "doubtful", h[k]["reasons"]
        assert h[k]["engine_side_pct"] < 99 and h[k]["gated_pct"] < 5
        assert h[k]["engine_side_disagreement_pct"] < 35
        assert any("motor_torque is 0 over the whole log" in x for x in h[k]["reasons"])
    assert "kalman, smoother are doubtful: motor_torque is 0" in r.stderr, r.stderr
    assert h["forward"]["verdict"] == "ok"       # the engine side is sound


def test_a_tenfold_low_engine_side_filter_on_the_truck_is_not_usable(truck):
    """The defect as issue 20 saw it: the Kalman rows on the engine side alone on the
    whole log, a tenth of the forward observer there, their wheel speeds gated: not
    usable, by the engine-side rule and by the disagreement with forward."""
    import dataclasses
    import warnings

    from clutchcal.estimators.available import run_available
    from clutchcal.evaluation.health import NOT_USABLE, assess
    from clutchcal.ingest import read_log
    from clutchcal.params import load_params

    log, params = read_log(truck[0]), load_params(truck[1])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        est, _ = run_available(log, params)
    km = dict(est.meta["kalman"])
    km["engine_only"] = np.ones(len(log), dtype=bool)
    low = 0.1 * est.columns["forward"]
    broken = dataclasses.replace(est, columns={**est.columns, "kalman": low,
                                               "smoother": low},
                                 meta={**est.meta, "kalman": km})
    v = assess(log, broken, params)
    for k in ("kalman", "smoother"):
        assert v[k].verdict == NOT_USABLE, v[k].reasons
        assert v[k].figures["engine_side_disagreement_pct"] > 80
    # and a filter that used the wheel speed is not judged by the engine-side rule:
    # the paper drive itself (engine side alone on ~40 %) stays ok
    assert all(x.verdict == "ok" for x in assess(
        *_paper_run(), calibration=None).values())


def _paper_run():
    import warnings

    from clutchcal.estimators.available import run_available
    from clutchcal.params import default_params
    from clutchcal.sim import simulate

    log, params = simulate("paper", seed=1, rate=50), default_params()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        est, _ = run_available(log, params)
    return log, est, params
