"""Throughput of the estimate chain on a synthetic 1 h log at 1 kHz (3.6 M samples).

    python benchmarks/bench_estimate.py [--hours 1] [--repeat 5]

The log is the paper scenario simulated at 1 kHz, tiled end to end (each copy is a
segment: the estimators restart at every copy). Reports medians, and in the same run
the ratios to a numpy ``a*b+c`` pass over the same number of samples (the floor) and
to the per-sample reference implementation (timed on a slice, scaled per sample).
Not a test: the machine is noisy.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from clutchcal.estimators import ESTIMATORS, run_estimators
from clutchcal.params import default_params
from clutchcal.signals import Log
from clutchcal.sim import simulate


def synthetic_log(hours: float) -> Log:
    base = simulate("paper", seed=1, rate=1000.0)
    n0 = len(base)
    reps = int(np.ceil(hours * 3600 * 1000 / n0))
    n = int(round(hours * 3600 * 1000))
    time_ = np.arange(n) * 1e-3
    sigs = {k: np.tile(v, reps)[:n] for k, v in base.signals.items()}
    segs = tuple((s, min(s + n0, n)) for s in range(0, n, n0))
    return Log(time_, sigs, {}, f"synthetic: paper x{reps} at 1 kHz", segs, {})


def median_time(fn, repeat: int) -> float:
    ts = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--hours", type=float, default=1.0)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--reference-samples", type=int, default=20000)
    a = ap.parse_args()
    params = default_params()
    log = synthetic_log(a.hours)
    n = len(log)
    only = list(ESTIMATORS)
    x, y, z = (log["engine_speed"], log["engine_torque_nominal"], log["motor_torque"])
    run_estimators(log.slice(0, 5000), params, only=only)      # warm up
    t_chain = median_time(lambda: run_estimators(log, params, only=only), a.repeat)
    t_floor = median_time(lambda: x * y + z, max(a.repeat, 7))
    sl = log.slice(0, a.reference_samples)
    t_ref = median_time(lambda: run_estimators(sl, params, only=only, reference=True), 1)
    t_ref_full = t_ref * n / len(sl)
    print(f"log: {log.source}, {n} samples, {len(log.segments)} segments")
    print(f"estimate chain ({', '.join(only)} + C_i): {t_chain * 1e3:.0f} ms median of "
          f"{a.repeat} -> {n / t_chain / 1e6:.1f} M samples/s")
    print(f"numpy a*b+c over the same samples: {t_floor * 1e3:.1f} ms -> chain / floor = "
          f"{t_chain / t_floor:.1f}x")
    print(f"per-sample reference: {len(sl) / t_ref / 1e3:.0f} k samples/s "
          f"({t_ref_full:.0f} s for the whole log) -> reference / chain = "
          f"{t_ref_full / t_chain:.0f}x")


if __name__ == "__main__":
    main()
