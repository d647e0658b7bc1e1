"""``clutchcal estimate``: outputs, metrics, errors."""

from __future__ import annotations

import json

import pandas as pd
from click.testing import CliRunner

from clutchcal.cli import main


def run(*args):
    return CliRunner().invoke(main, list(args))


def test_no_log_runs_the_paper_scenario(tmp_path):
    out, met = tmp_path / "e.csv", tmp_path / "m.json"
    r = run("estimate", "-o", str(out), "--metrics", str(met))
    assert r.exit_code == 0, r.output
    assert "built-in paper scenario" in r.stderr if hasattr(r, "stderr") else True
    df = pd.read_csv(out)
    for c in ("time", "nominal_raw", "nominal_scaled", "forward", "forward_feedforward",
              "reverse", "combined", "torque_constant", "clutch_torque_true"):
        assert c in df.columns
    m = json.loads(met.read_text())
    assert m["reference"] == "clutch_torque_true"
    assert "Combined" in r.output
    r2 = run("estimate", "-o", str(out))
    assert r2.exit_code == 2 and "exists" in r2.output
    assert run("estimate", "-o", str(out), "--force").exit_code == 0


def test_parquet_and_only(tmp_path):
    log = tmp_path / "p.csv"
    assert run("simulate", "-o", str(log)).exit_code == 0
    df = pd.read_csv(log).drop(columns=["wheel_speed"])
    df.to_csv(log, index=False)
    out = tmp_path / "e.parquet"
    r = run("estimate", str(log), "-o", str(out))
    assert r.exit_code == 2
    assert "wheel_speed" in r.output and "reverse" in r.output and not out.exists()
    r = run("estimate", str(log), "-o", str(out), "--only", "forward,nominal_scaled")
    assert r.exit_code == 0, r.output
    assert set(pd.read_parquet(out).columns) >= {"time", "forward", "nominal_scaled"}


def test_missing_file_and_bad_params(tmp_path):
    r = run("estimate", str(tmp_path / "nope.csv"), "-o", str(tmp_path / "e.csv"))
    assert r.exit_code == 2 and "Error" in r.output
    bad = tmp_path / "bad.toml"
    bad.write_text("[driveline]\nengine_inertia = -1\n")
    r = run("estimate", "--params", str(bad), "-o", str(tmp_path / "e.csv"))
    assert r.exit_code == 2 and not (tmp_path / "e.csv").exists()


def test_several_logs_give_named_metrics_and_bad_suffix_fails_first(tmp_path):
    import json

    from click.testing import CliRunner

    from clutchcal.cli import main
    from clutchcal.ingest import write_canonical
    from clutchcal.sim import simulate

    logs = [str(write_canonical(simulate("paper", seed=s), tmp_path / f"p{s}.csv"))
            for s in (1, 2)]
    m = tmp_path / "m.json"
    r = CliRunner().invoke(main, ["estimate", *logs, "-o", str(tmp_path / "e.csv"),
                                  "--metrics", str(m), "--only", "forward,combined"])
    assert r.exit_code == 0, r.output
    assert [x["log"] for x in json.loads(m.read_text())] == logs
    r = CliRunner().invoke(main, ["estimate", *logs, "-o", str(tmp_path / "e.txt")])
    assert r.exit_code == 2 and "unsupported output format" in r.output
    assert "RMS" not in r.output  # refused before estimating
