"""Health verdicts and band coverage on deliberately wrong runs (issue 20).

Measures, never asserts. For each built-in scenario (and, with ``--fleet-seed``, the
vehicles of a development fleet drawn from that seed, never 2000-2999), runs the
estimators on the log as it is and on deliberately wrong versions of it:

=============  ================================================================
fault          what is wrong
=============  ================================================================
``none``       nothing (the log with its own parameters)
``vehicle``    another vehicle's parameter file (fleet vehicle 0 of seed 1300)
``ci_x1.3``    a calibration whose C_i is 1.3 x the log's own fit
``wheel_unit`` the wheel speed in rpm where rad/s is expected (x 60/2π)
``wheel_late`` the wheel speed 100 ms late
``2hz``        the log decimated to 2 Hz
``motor_sign`` the motor torque's sign flipped
=============  ================================================================

and prints, per scenario and fault, each estimator's verdict (ok / doubtful / not
usable; ``-`` left out) and RMS against the truth, then the ±2σ coverage of the
banded estimators, overall and per regime (on the unfaulted log). The verdicts use
no truth; the RMS column is there to show what the fault costs.

    python benchmarks/bench_health.py                    # built-in scenarios, 100 Hz
    python benchmarks/bench_health.py --rate 1000        # at 1 kHz
    python benchmarks/bench_health.py --fleet-seed 1200 --vehicles 4
    python benchmarks/bench_health.py --verdicts         # the docs' verdict table

``--verdicts`` instead prints each estimator's verdict on every log in
``sample_logs/`` (with its channel map and the ``params.toml`` beside it), the real
OBD2 MF4 of ``../shared/reference/mdf`` (its DBC, the map of
``tests/cli/test_cli_engine_only_real_log.py``, no parameter file) and the truck-like
stand-in (:func:`truck_stand_in` of the paper drive at 50 Hz, written to CSV, with the
sample logs' ``params.toml`` as its own file), read from files as a user's logs are.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import warnings
from pathlib import Path

import numpy as np

from clutchcal.calibration.file import Calibration
from clutchcal.estimators.available import run_available
from clutchcal.evaluation.coverage import band_coverage
from clutchcal.evaluation.health import assess
from clutchcal.evaluation.metrics import default_window, evaluate
from clutchcal.params import default_params
from clutchcal.signals import Log

SHOW = ("forward", "combined", "kalman", "smoother")
FAULTS = ("none", "vehicle", "ci_x1.3", "wheel_unit", "wheel_late", "2hz", "motor_sign")


def _with(log: Log, **signals) -> Log:
    sig = dict(log.signals)
    sig.update(signals)
    return Log(log.time, sig, dict(log.units), log.source, log.segments, log.meta)


def _decimate(log: Log, step: int) -> Log:
    idx = np.arange(0, len(log), step)
    sig = {k: v[idx] for k, v in log.signals.items()}
    return Log(log.time[idx], sig, dict(log.units), log.source, ((0, idx.size),),
               log.meta)


def _late(log: Log, name: str, seconds: float) -> Log:
    dt = float(np.median(np.diff(log.time)))
    k = int(round(seconds / dt))
    x = log[name]
    return _with(log, **{name: np.r_[np.full(k, x[0]), x[:-k]]})


#: The truck-like stand-in's signals: what a conventional truck's J1939 log maps to
#: (engine speed and torque, the input-shaft speed as ``motor_speed``, a wheel-based
#: speed, the gear; no clutch states, no brake flags), plus the motor torque mapped
#: to 0 and the truth kept for scoring only.
TRUCK_SIGNALS = ("engine_speed", "motor_speed", "wheel_speed", "engine_torque_nominal",
                 "motor_torque", "gear", "vehicle_speed", "clutch_torque_true")


def truck_stand_in(log: Log, wheel_period: float = 0.1) -> Log:
    """The truck-like stand-in of issue 20 from a simulated drive: a log as a user's
    map makes of a conventional truck — motor speed = input-shaft speed (on a P2 the
    motor sits on it), motor torque 0 (the map's constant), the wheel speed updated
    every ``wheel_period`` (the J1939 wheel speed at 10 Hz on a faster raster), no
    clutch states; not the built-in simulation any more (its metadata dropped), so it
    is judged as a user's log with its own parameter file."""
    t = log.time
    held = np.searchsorted(t, np.floor(t / wheel_period + 1e-9) * wheel_period - 1e-9)
    sig = {k: log[k] for k in TRUCK_SIGNALS if k in log}
    sig["wheel_speed"] = log["wheel_speed"][held]
    sig["motor_torque"] = np.zeros(len(log))
    return Log(t, sig, {k: log.units[k] for k in sig if k in log.units},
               f"truck stand-in of {log.source}", log.segments, {})


def other_vehicle():
    from clutchcal.sim.population import draw_vehicle

    p = draw_vehicle(1300, 0).params
    return dataclasses.replace(p, source="fleet seed 1300 vehicle 0 (another vehicle)")


def faulted(fault: str, log: Log, params):
    """(log, params, calibration) of one fault."""
    cal = None
    if fault == "vehicle":
        params = other_vehicle()
    elif fault == "ci_x1.3":
        from clutchcal.estimators.kalman.modes import estimate_torque_constant

        cal = Calibration(torque_constant=1.3 * estimate_torque_constant(log, params),
                          torque_constant_stderr=0.005)
    elif fault == "wheel_unit":
        log = _with(log, wheel_speed=log["wheel_speed"] * 60 / (2 * math.pi))
    elif fault == "wheel_late":
        log = _late(log, "wheel_speed", 0.1)
    elif fault == "2hz":
        dt = float(np.median(np.diff(log.time)))
        log = _decimate(log, max(1, int(round(0.5 / dt))))
    elif fault == "motor_sign":
        log = _with(log, motor_torque=-log["motor_torque"])
    return log, params, cal


def one(log: Log, params, fault: str):
    log, params, cal = faulted(fault, log, params)
    # the faulted log no longer counts as the built-in simulation for the
    # parameter-provenance check only where its parameters are not its own
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        est, _ = run_available(log, params, cal)
        verdicts = assess(log, est, params, calibration=cal)
        m = evaluate(log, est, params=params) if est.reference_name else None
    return est, verdicts, m, log


def row(label, fault, verdicts, m):
    cells = []
    for k in SHOW:
        v = verdicts.get(k)
        rms = m.rms_nm.get(k) if m is not None else None
        cells.append("-" if v is None else
                     f"{v.verdict}" + (f" ({rms:.1f})" if rms is not None else ""))
    return f"| {label} | {fault} | " + " | ".join(cells) + " |"


def logs(args):
    from clutchcal.sim import simulate

    for sc in ("paper", "proving-ground"):
        yield sc, simulate(sc, seed=1, rate=args.rate), default_params()
    if args.fleet_seed is not None:
        from clutchcal.sim.fleet import EVALUATION_SEEDS

        if args.fleet_seed in EVALUATION_SEEDS:
            raise SystemExit("that is an evaluation seed (clutchcal.sim.fleet."
                             "EVALUATION_SEEDS): not here")
        from clutchcal.sim.fleet import vehicle_drives
        from clutchcal.sim.population import draw_vehicle

        for i in range(args.vehicles):
            v = draw_vehicle(args.fleet_seed, i)
            for k, sc in enumerate(vehicle_drives(v, seed=args.fleet_seed, index=i,
                                                  drives=1, duration=args.duration)):
                lg = simulate(sc, seed=args.fleet_seed * 100_000 + i * 100 + k + 1,
                              rate=v.rate, truth=v.truth, errors=v.errors,
                              sensors=v.sensors, cache=False)
                yield f"fleet {args.fleet_seed} {v.name}", lg, v.params


def verdict_logs(tmp: Path):
    """(label, path, params, channel map, dbc) of the ``--verdicts`` table."""
    import re

    import pandas as pd

    from clutchcal.params import load_params
    from clutchcal.sim import simulate

    root = Path(__file__).resolve().parents[1]
    sample = root / "sample_logs"
    own = load_params(sample / "params.toml")
    maps = {".csv": None, ".log": "paper_can_map.toml", ".blf": "paper_can_map.toml",
            ".mcap": "paper_mcap_map.toml", ".mf4": "paper_mdf_map.toml"}
    for f in sorted(sample.glob("*")):
        if f.suffix in maps:
            m = maps[f.suffix]
            yield f"sample_logs/{f.name}", f, own, m and sample / m, ()
    mdf = root.parent / "shared" / "reference" / "mdf"
    if not mdf.is_dir():
        mdf = Path("/work/shared/reference/mdf")
    src = (root / "tests" / "cli" / "test_cli_engine_only_real_log.py").read_text()
    (tmp / "obd2.toml").write_text(re.search(r'MAP = """(.*?)"""', src, re.DOTALL).group(1))
    if (mdf / "obd2_canedge_sample.mf4").exists():
        yield ("real OBD2 MF4 (obd2_canedge_sample.mf4, no --params)",
               mdf / "obd2_canedge_sample.mf4", None, tmp / "obd2.toml",
               (mdf / "obd2_mode01.dbc",))
    lg = truck_stand_in(simulate("paper", seed=1, rate=50))
    pd.DataFrame({"time": lg.time, **lg.signals}).to_csv(tmp / "truck.csv", index=False)
    yield "truck stand-in (paper drive, 50 Hz)", tmp / "truck.csv", own, None, ()


def verdict_table() -> None:
    """The ``--verdicts`` table (module docstring)."""
    import tempfile

    from clutchcal.batch import estimate_log

    rows = ("nominal_raw", "nominal_scaled", "forward", "forward_feedforward", "reverse",
            "combined", "combined_paper", "kalman", "smoother")
    short = {"nominal_raw": "raw", "nominal_scaled": "scaled", "forward": "fwd",
             "forward_feedforward": "fwd+FF", "reverse": "rev", "combined": "comb",
             "combined_paper": "comb (paper)", "kalman": "Kalman", "smoother": "smoother"}
    abbrev = {"ok": "ok", "doubtful": "doubtful", "not usable": "**not usable**"}
    print("| log | " + " | ".join(short[k] for k in rows) + " |")
    print("|---|" + "---|" * len(rows))
    why = []
    with tempfile.TemporaryDirectory() as d:
        for label, path, params, cmap, dbc in verdict_logs(Path(d)):
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                res = estimate_log(path, params=params or default_params(), channel_map=cmap,
                                   dbc=dbc)
            h = res.health
            print(f"| {label} | " + " | ".join(abbrev[h[k]["verdict"]] if k in h else "–"
                                               for k in rows) + " |", flush=True)
            for k in rows:
                if k in h and h[k]["verdict"] != "ok":
                    why.append(f"- {label}, {k}: " + "; ".join(h[k]["reasons"]))
    print("\n" + "\n".join(why))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rate", type=float, default=100.0)
    ap.add_argument("--fleet-seed", type=int, default=None)
    ap.add_argument("--vehicles", type=int, default=4)
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--faults", default=",".join(FAULTS))
    ap.add_argument("--verdicts", action="store_true")
    args = ap.parse_args()
    if args.verdicts:
        verdict_table()
        return
    faults = args.faults.split(",")
    print("| log | fault | " + " | ".join(f"{k} verdict (RMS N m)" for k in SHOW) + " |")
    print("|---|---|" + "---|" * len(SHOW))
    cover = []
    detect = {f: [0, 0] for f in faults}
    for label, log, params in logs(args):
        for fault in faults:
            try:
                est, verdicts, m, flog = one(log, params, fault)
            except Exception as e:      # a crash is a finding too
                print(f"| {label} | {fault} | error: {type(e).__name__}: {e} |" +
                      " |" * (len(SHOW) - 1), flush=True)
                continue
            print(row(label, fault, verdicts, m), flush=True)
            if fault != "none":
                bad = any(v.verdict != "ok" for k, v in verdicts.items()
                          if k in SHOW) or any(k not in verdicts for k in SHOW)
                detect[fault][0] += bad
                detect[fault][1] += 1
            elif m is not None:
                w, _ = default_window(flog)
                cov, by, counts = band_coverage(flog, est, w, params)
                cover.append((label, cov, by, counts))
            if fault == "none":
                for k, v in verdicts.items():
                    if v.verdict != "ok":
                        print(f"|   | ({k}: {'; '.join(v.reasons)}) |" + " |" * len(SHOW))
    print()
    print("| fault | runs flagged (any of " + ", ".join(SHOW) + " not ok or left out) |")
    print("|---|---|")
    for f, (a, b) in detect.items():
        if b:
            print(f"| {f} | {a} of {b} |")
    print()
    print("| log | estimator | coverage % | engagement | shift | braking | cruise |")
    print("|---|---|---|---|---|---|---|")
    for label, cov, by, counts in cover:
        for k, c in cov.items():
            cells = [f"{by[k][r]:.1f} ({counts[r]})" if r in by[k] else "-"
                     for r in ("engagement", "shift", "braking", "cruise")]
            print(f"| {label} | {k} | {c:.1f} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
