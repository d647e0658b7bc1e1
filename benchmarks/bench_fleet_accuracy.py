"""Accuracy of every estimator over a simulated fleet, in the user's workflow.

    python benchmarks/bench_fleet_accuracy.py [--vehicles 40] [--seed 1000] [--workers 2]
        [--fleet DIR] [--workflow calibrate|catalogue] [--json OUT]

Simulates a fleet (``clutchcal simulate --fleet``; the default seed 1000 is a
development seed: seeds below 2000 are for development, 2000–2999 the evaluation range,
measured once at the end of a piece of work, never as a default) unless ``--fleet``
names one, then, per vehicle:

- ``calibrate`` (default): ``clutchcal calibrate`` on its first drive with its own
  catalogue ``params.toml``, then ``clutchcal estimate --calibration`` on its second
  drive — the calibration is scored against the manifest's truth and the estimates
  against the second drive's true clutch torque;
- ``catalogue``: ``clutchcal estimate`` on every drive with the catalogue parameters
  only (C_i from the log's own idle charging, as ``estimate`` does by default).

Prints the fleet table (pooled, median and worst RMS per estimator; on how many vehicles
each is worse than the forward observer) and the calibration errors. This is a
benchmark, not a test: it measures, it asserts nothing.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from functools import partial
from pathlib import Path

from clutchcal.campaign import read_manifest
from clutchcal.evaluation.fleet import (
    FleetRow,
    fitted_values,
    fleet_goals,
    fleet_summary,
    goals_table,
    kalman_nis,
    summary_table,
)
from clutchcal.parallel import map_jobs


def _describe(v: dict) -> dict:
    return {"transmission": v["transmission"], "gears": v["gears"], "rate": v["rate"],
            "mass": v["truth"]["mass"], "torque_sensor": v["truth"].get("torque_sensor")}


def score_vehicle(v: dict, *, root: str, workflow: str) -> list[FleetRow]:
    """One vehicle's rows (runs on a worker)."""
    from clutchcal.batch import estimate_log
    from clutchcal.calibration.run import calibrate
    from clutchcal.errors import ClutchcalError
    from clutchcal.ingest import read_log
    from clutchcal.params import load_params

    base = Path(root)
    params = load_params(base / v["params"])
    logs = [base / d["log"] for d in v["drives"]]
    rows = []
    try:
        if workflow == "calibrate":
            cal = calibrate([read_log(logs[0])], params).calibration()
            targets = logs[1:] or logs
        else:
            cal, targets = None, logs
        fitted = fitted_values(cal)
        for path in targets:
            res = estimate_log(path, params=params, calibration=cal)
            m = res.metrics
            fit = dict(fitted)
            fit.setdefault("torque_constant", res.torque_constant)
            rows.append(FleetRow(str(path.relative_to(base)), v["name"], m.samples,
                                 dict(m.rms_nm), dict(m.improvement_pct), fit, v["truth"],
                                 _describe(v), coverage_pct=dict(m.coverage_pct),
                                 health={k: h["verdict"] for k, h in res.health.items()},
                                 rms_by_regime_nm={k: dict(x) for k, x in
                                                   m.rms_by_regime_nm.items()},
                                 nis=kalman_nis(res.health)))
    except ClutchcalError as e:
        rows.append(FleetRow(str(logs[-1].relative_to(base)), v["name"], error=e.line(),
                             describe=_describe(v)))
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--vehicles", type=int, default=40)
    ap.add_argument("--seed", type=int, default=1000)
    ap.add_argument("--duration", type=float, default=180.0)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--fleet", type=Path, help="an existing fleet folder")
    ap.add_argument("--workflow", choices=["calibrate", "catalogue"], default="calibrate")
    ap.add_argument("--json", type=Path, help="write the rows and the summary as JSON")
    a = ap.parse_args()
    tmp = None
    root = a.fleet
    if root is None:
        from clutchcal.sim.fleet import simulate_fleet

        tmp = tempfile.TemporaryDirectory()
        root = Path(tmp.name) / "fleet"
        t0 = time.perf_counter()
        simulate_fleet(root, vehicles=a.vehicles, seed=a.seed, drives=2,
                       duration=a.duration, fmt="parquet", workers=a.workers)
        print(f"simulated {a.vehicles} vehicles x 2 drives (seed {a.seed}) in "
              f"{time.perf_counter() - t0:.1f} s", file=sys.stderr)
    manifest = read_manifest(root)
    t0 = time.perf_counter()
    job = partial(score_vehicle, root=str(root), workflow=a.workflow)
    rows = [r for rs in map_jobs(job, manifest["vehicles"], workers=a.workers) for r in rs]
    print(f"scored {len(rows)} logs ({a.workflow}) in {time.perf_counter() - t0:.1f} s",
          file=sys.stderr)
    summary = fleet_summary(rows)
    print(f"fleet seed {manifest['seed']}, {len(manifest['vehicles'])} vehicles, "
          f"workflow {a.workflow}")
    print(summary_table(summary))
    goals = fleet_goals(rows)
    print()
    print(goals_table(goals))
    if a.json:
        from dataclasses import asdict

        from clutchcal.evaluation.metrics import json_safe

        a.json.write_text(json.dumps(json_safe({"rows": [asdict(r) for r in rows],
                                                "summary": summary, "goals": goals}),
                                      indent=1) + "\n")


if __name__ == "__main__":
    main()
