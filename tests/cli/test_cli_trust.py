"""``clutchcal estimate`` on logs it should not trust blindly (issue 20): no reference,
no parameter file, a raster too slow for the observers."""

from __future__ import annotations

import json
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


def test_the_truck_stand_in_kalman_rows_are_not_usable(truck, tmp_path):
    log, params = truck
    met = tmp_path / "m.json"
    r = run("estimate", str(log), "--params", str(params), "-o", str(tmp_path / "e.csv"),
            "--metrics", str(met))
    assert r.exit_code == 0, r.output
    h = json.loads(met.read_text())["health"]
    for k in ("kalman", "smoother"):
        assert h[k]["verdict"] == "not usable", h[k]["reasons"]
        assert h[k]["engine_side_pct"] > 99
        assert any(x.startswith("not usable: on the engine side alone on 100 % of the "
                                "log and") for x in h[k]["reasons"]), h[k]["reasons"]
    for k in ("kalman", "smoother"):
        assert f"{k} is not usable:" in r.stderr, r.stderr
    assert re.search(r"on the engine side alone on 100 % of the log and \d+ % of its "
                     "wheel-speed measurements failed the NIS gate", r.stderr), r.stderr
    assert h["forward"]["verdict"] == "ok"       # the engine side is sound


def test_the_truck_stand_in_is_not_usable_on_a_kalman_that_agrees_with_forward(truck):
    """Once the engine-side-only filter agrees with the forward observer (the defect
    issue 20 names, fixed apart), the verdict must stay: the wheel speed it had
    refutes its model (gated far above the doubtful share), it brings nothing."""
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
    fixed = dataclasses.replace(est, columns={**est.columns, "kalman": est.columns["forward"],
                                              "smoother": est.columns["forward"]})
    v = assess(log, fixed, params)
    for k in ("kalman", "smoother"):
        f = v[k].figures
        assert f["engine_side_disagreement_pct"] < 1 and f["gated_pct"] > 5
        assert v[k].verdict == NOT_USABLE, v[k].reasons
        assert any(x.startswith("not usable: on the engine side alone") and
                   "failed the NIS gate" in x for x in v[k].reasons), v[k].reasons
    # and a filter that used the wheel speed is not judged by this rule: the paper
    # drive itself (engine side alone on ~40 %) stays ok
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
