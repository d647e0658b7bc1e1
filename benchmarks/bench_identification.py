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

``--fleet N --seed S`` instead runs the user's workflow on the first N vehicles of the
realistic fleet ``clutchcal simulate --fleet N --seed S`` (issue 19; development seeds
only, the evaluation range is refused): ``calibrate`` on each vehicle's first drive
(180 s, as the fleet writes it) with its owner's catalogue parameter file, scored
against the manifest's truth (:func:`clutchcal.sim.fleet.truth_summary`), per vehicle
and counted separately for the vehicles with and without the flywheel torque sensor,
a refusal ("not identifiable") counted as a miss and listed with its reason:

    J_v within 3 %, shaft stiffness within 10 % of the series stiffness of shaft and
    tyre, J_s within 3 % (torque-sensor vehicles), wheel-speed latency within 2 ms

The latency's truth is the wheel speed's delay behind the motor speed's: each one's
bus latency plus its mean jitter, the wheel speed's plus half its counting gate (a
mean over the gate is that much late; the manifest's ``wheel_speed_delay``). Beside
the goals, for reading them: J_v against ``s J_v`` (``s`` the motor torque's scale
error, which no speed separates from J_v without a torque sensor), the stiffness
against the shaft's own, the latency against the bus latencies alone.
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


FLEET_GOALS = {"J_v": 0.03, "k_series": 0.10, "J_s": 0.03, "latency_ms": 2.0}


def run_fleet_vehicle(seed: int, index: int) -> dict:
    """``calibrate`` on drive 1 of fleet vehicle ``index`` of ``seed``, scored."""
    from clutchcal.sim.fleet import truth_summary, vehicle_drives
    from clutchcal.sim.population import draw_vehicle

    v = draw_vehicle(seed, index)
    sc = vehicle_drives(v, seed=seed, index=index, drives=1, duration=180.0)[0]
    log = simulate(sc, seed=seed * 100_000 + index * 100 + 1, rate=v.rate, truth=v.truth,
                   errors=v.errors, sensors=v.sensors, cache=False)
    tr = truth_summary(v)
    t0 = time.perf_counter()
    run = calibrate([log], v.params)
    seconds = time.perf_counter() - t0
    fits = run.identification.fits if run.identification else {}
    why = {}

    def val(name, fit=None):
        f = fit if fit is not None else fits.get(name)
        if f is not None and f.success:
            return f.value
        why[name] = f.message if f is not None else dict(
            run.identification.skipped if run.identification else ()).get(
                name, dict(run.skipped).get(name, "not run"))
        return float("nan")

    from clutchcal.evaluation.fleet import wheel_speed_delay_behind_motor

    wb = tr["bus"]["wheel_speed"]
    delay = wheel_speed_delay_behind_motor(tr)
    lat = val("wheel_speed_latency")
    jv = val("equivalent_inertia")
    k = val("shaft_stiffness")
    out = {
        "index": index, "name": v.name, "sensor": bool(tr["torque_sensor"]),
        "rate": v.rate, "period_ms": wb["period"] * 1e3, "seconds": seconds,
        "motor_scale": tr["motor_torque_scale"],
        "J_v": jv / tr["equivalent_inertia"] - 1,
        "J_v_sJ": jv / (tr["motor_torque_scale"] * tr["equivalent_inertia"]) - 1,
        "k_series": k / tr["series_stiffness"] - 1,
        "k_shaft": k / tr["shaft_stiffness"] - 1,
        "latency_ms": (lat - delay) * 1e3,
        "latency_bus_ms": (lat - tr["wheel_speed_latency_behind_motor"]) * 1e3,
        "J_s": float("nan"),
    }
    if tr["torque_sensor"]:
        js = val("sensor_inertia", run.sensor) if run.sensor is not None else float("nan")
        if run.sensor is None:
            why["sensor_inertia"] = dict(run.skipped).get("sensor_inertia", "not run")
        out["J_s"] = js / tr["sensor_inertia"] - 1
    out["why"] = why
    return out


def fleet(n: int, seed: int) -> None:
    """The ``--fleet`` mode (module docstring)."""
    from clutchcal.sim.fleet import EVALUATION_SEEDS

    if seed in EVALUATION_SEEDS:
        raise SystemExit(f"--seed {seed} is in the evaluation range "
                         "(clutchcal.sim.fleet.EVALUATION_SEEDS): not for development "
                         "measurements")
    pct = lambda x: f"{100 * x:+6.1f}" if np.isfinite(x) else "     -"  # noqa: E731
    ms = lambda x: f"{x:+6.2f}" if np.isfinite(x) else "     -"  # noqa: E731
    hdr = (f"{'#':>2} {'S':>1} {'Hz':>5} {'P ms':>4} {'s_m':>6} | {'J_v %':>6} "
           f"{'(sJ) %':>6} {'k/ser %':>7} {'(shaft)':>7} {'J_s %':>6} {'L ms':>6} "
           f"{'(bus)':>6} {'s':>5}")
    print(f"fleet seed {seed}, vehicles 0-{n - 1}, calibrate on drive 1 (180 s)")
    print(hdr)
    print("-" * len(hdr))
    rows = []
    for i in range(n):
        r = run_fleet_vehicle(seed, i)
        rows.append(r)
        print(f"{i:2d} {'S' if r['sensor'] else '-':>1} {r['rate']:5.0f} {r['period_ms']:4.0f} "
              f"{r['motor_scale']:6.3f} | {pct(r['J_v'])} {pct(r['J_v_sJ'])} "
              f"{pct(r['k_series']):>7} {pct(r['k_shaft']):>7} {pct(r['J_s'])} "
              f"{ms(r['latency_ms'])} {ms(r['latency_bus_ms'])} {r['seconds']:5.1f}",
              flush=True)
    print()
    for label, group in (("with torque sensor", [r for r in rows if r["sensor"]]),
                         ("without torque sensor", [r for r in rows if not r["sensor"]])):
        print(f"{label}: {len(group)} vehicle(s)")
        for key, tol in FLEET_GOALS.items():
            if key == "J_s" and label.startswith("without"):
                continue
            errs = np.array([r[key] for r in group], dtype=float)
            if errs.size == 0:
                continue
            hit = np.isfinite(errs) & (np.abs(errs) <= tol)
            unit = "ms" if key.endswith("_ms") else "%"
            scale = 1.0 if unit == "ms" else 100.0
            misses = [f"#{r['index']} {errs[j] * scale:+.1f}" for j, r in enumerate(group)
                      if np.isfinite(errs[j]) and not hit[j]]
            name = {"J_v": "equivalent_inertia", "k_series": "shaft_stiffness",
                    "J_s": "sensor_inertia", "latency_ms": "wheel_speed_latency"}[key]
            refused = [f"#{r['index']} ({r['why'].get(name, '?')})" for j, r in
                       enumerate(group) if not np.isfinite(errs[j])]
            print(f"  {key:>10}: {hit.sum()}/{errs.size} within {tol * scale:g} {unit}"
                  f" (goal >= 90 %); misses: {', '.join(misses) or 'none'}; "
                  f"refused: {len(refused)}")
            for line in refused:
                print(f"              {line}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=12)
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--fleet", type=int, default=0, metavar="N",
                    help="score the first N vehicles of the realistic fleet of --seed")
    args = ap.parse_args()
    if args.fleet:
        fleet(args.fleet, args.seed)
        return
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
