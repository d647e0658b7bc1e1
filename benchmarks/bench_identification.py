"""Identification accuracy over plant and sensor variations (issue 12, item 2).

Draws ``--n`` variations of the simulated vehicle with a seeded generator — mass
1200–2500 kg, drive-shaft stiffness ±50 % of 12000 N m/rad, wheel-speed update period
10/20/50 ms and latency 0–40 ms, log rate 100/200/1000 Hz — drives the proving-ground
scenario with each, runs ``calibrate`` (J_s, C_i and the identification) with a
nominal parameter file that knows the vehicle's mass and nothing else of it, and
prints one row per variation and the hit counts against the goals:

    stiffness within 10 %, J_v within 3 %, wheel-speed latency within 2 ms,
    J_s within 3 %, C_i within 2 %

The latency's truth is the wheel speed's delay behind the motor speed (that is what a
log can show and what the reverse path needs): the wheel-speed latency minus the motor
speed's. Not a test: ``python benchmarks/bench_identification.py [--n 12] [--seed 7]``.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from clutchcal.calibration.run import calibrate  # noqa: E402
from clutchcal.params import default_params  # noqa: E402
from clutchcal.sim import TRUE_VEHICLE, SensorSet, simulate  # noqa: E402
from clutchcal.sim.truth import _default_sensors  # noqa: E402

GOALS = {"k_o": 0.10, "J_v": 0.03, "latency_ms": 2.0, "J_s": 0.03, "C_i": 0.02}


def variations(n: int, seed: int) -> list[dict]:
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        out.append({"mass": float(rng.uniform(1200, 2500)),
                    "stiffness": float(12000 * rng.uniform(0.5, 1.5)),
                    "period": float(rng.choice([0.01, 0.02, 0.05])),
                    "latency": float(rng.uniform(0.0, 0.04)),
                    "rate": float(rng.choice([100.0, 200.0, 1000.0]))})
    return out


def run_one(v: dict) -> dict:
    truth = dataclasses.replace(TRUE_VEHICLE, mass=v["mass"], shaft_stiffness=v["stiffness"])
    sensors = _default_sensors()
    sensors["wheel_speed"] = dataclasses.replace(sensors["wheel_speed"], period=v["period"],
                                                 latency=v["latency"])
    log = simulate("proving-ground", truth=truth, sensors=SensorSet(sensors), rate=v["rate"])
    base = default_params()
    params = dataclasses.replace(base, vehicle=dataclasses.replace(
        base.vehicle, mass=v["mass"], equivalent_inertia=1.1 * truth.equivalent_inertia))
    t0 = time.perf_counter()
    run = calibrate([log], params)
    seconds = time.perf_counter() - t0
    fits = run.identification.fits
    tr = log.meta["truth"]
    lat_truth = v["latency"] - sensors["motor_speed"].latency

    def val(name):
        f = fits.get(name)
        return f.value if f is not None and f.success else float("nan")

    return {
        **v, "seconds": seconds,
        "k_o": val("shaft_stiffness") / v["stiffness"] - 1,
        "b_o": val("shaft_damping") / truth.shaft_damping - 1,
        "J_v": val("equivalent_inertia") / truth.equivalent_inertia - 1,
        "K_rr": val("rolling_resistance") / truth.rolling_resistance - 1,
        "C_dA": val("drag_area") / truth.drag_area - 1,
        "latency_ms": (val("wheel_speed_latency") - lat_truth) * 1e3,
        "period_ms": (val("wheel_speed_period") - v["period"]) * 1e3,
        "J_s": (run.sensor.value / tr["sensor_inertia"] - 1) if run.sensor else float("nan"),
        "C_i": (run.torque_constant.value / tr["torque_constant"] - 1)
        if run.torque_constant else float("nan"),
        "why": {n: f.message for n, f in fits.items() if not f.success},
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=12)
    ap.add_argument("--seed", type=int, default=7)
    args = ap.parse_args()
    rows = []
    hdr = (f"{'#':>2} {'mass':>6} {'k_o':>6} {'P ms':>4} {'L ms':>5} {'Hz':>5} | "
           f"{'k_o %':>6} {'b_o %':>6} {'J_v %':>6} {'K_rr %':>7} {'C_dA %':>7} "
           f"{'L err':>6} {'P err':>5} {'J_s %':>6} {'C_i %':>6} {'s':>5}")
    print(hdr)
    print("-" * len(hdr))
    for i, v in enumerate(variations(args.n, args.seed)):
        r = run_one(v)
        rows.append(r)
        pct = lambda x: f"{100 * x:6.1f}" if np.isfinite(x) else "     -"  # noqa: E731
        print(f"{i:2d} {v['mass']:6.0f} {v['stiffness']:6.0f} {v['period'] * 1e3:4.0f} "
              f"{v['latency'] * 1e3:5.1f} {v['rate']:5.0f} | {pct(r['k_o'])} {pct(r['b_o'])} "
              f"{pct(r['J_v'])} {pct(r['K_rr']):>7} {pct(r['C_dA']):>7} "
              f"{r['latency_ms']:6.2f} {r['period_ms']:5.1f} {pct(r['J_s'])} "
              f"{pct(r['C_i'])} {r['seconds']:5.1f}", flush=True)
        for name, why in r["why"].items():
            print(f"     {name}: {why}")
    print()
    n = len(rows)
    for key, tol in GOALS.items():
        errs = np.array([r[key] for r in rows], dtype=float)
        hit = np.isfinite(errs) & (np.abs(errs) <= tol)
        worst = int(np.nanargmax(np.abs(errs))) if np.isfinite(errs).any() else -1
        unit = "ms" if key.endswith("_ms") else "%"
        scale = 1.0 if unit == "ms" else 100.0
        print(f"{key:>10}: {hit.sum()}/{n} within {tol * scale:g} {unit} "
              f"({100 * hit.mean():.0f} %; goal >= 90 %), not identified "
              f"{int((~np.isfinite(errs)).sum())}, worst #{worst} "
              f"{errs[worst] * scale:+.2f} {unit}, median |err| "
              f"{np.nanmedian(np.abs(errs)) * scale:.2f} {unit}")


if __name__ == "__main__":
    main()
