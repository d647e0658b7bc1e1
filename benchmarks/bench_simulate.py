"""How long the simulator takes: the compiled 1 ms plant against its Python reference.

Run: ``python benchmarks/bench_simulate.py [--repeat 5] [--hours 1]``. Prints medians of
``--repeat`` fresh (uncached) runs:

- the built-in scenarios (paper 40 s, proving-ground 180 s): plant, and plant + sensors
  at 100 Hz (``simulate``);
- a long drive made by repeating proving-ground's pedals (and road) for ``--hours``:
  plant only, and plant + sensors at 100 Hz and 1 kHz;
- the same-run references on the first ``--ref-seconds`` of proving-ground, scaled to an
  hour: the same step run as Python (``integrate(compiled=False)``, which the compiled
  one is tested against bit for bit), and the old pure-Python plant (lists and floats,
  before it was compiled) from git commit ``--old-commit``, in a subprocess.

The first line says how long loading the compiled loop took (numba import and its
cache; a first run after an install compiles it, about 15 s).
"""

from __future__ import annotations

import argparse
import dataclasses
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from _timing import median_time  # noqa: E402

from clutchcal.sim import MODEL_ERRORS, TRUE_VEHICLE, simulate  # noqa: E402
from clutchcal.sim.plant import integrate  # noqa: E402
from clutchcal.sim.scenarios import PROVING_GROUND, SCENARIOS, Scenario  # noqa: E402


def repeated(sc: Scenario, hours: float) -> Scenario:
    """``sc``'s pedals, wind and road repeated back to back for ``hours``."""
    k = max(1, round(hours * 3600 / sc.duration))
    dist = 2000.0  # proving-ground drives 1.96 km; the road repeats every 2 km

    def rep(bp, period):
        return tuple((x + j * period, y) for j in range(k) for x, y in bp)

    cruise = tuple((a + j * sc.duration, b + j * sc.duration, v)
                   for j in range(k) for a, b, v in sc.cruise)
    return dataclasses.replace(
        sc, name=f"{sc.name} x{k}", duration=k * sc.duration,
        throttle=rep(sc.throttle, sc.duration + 1e-3), brake=rep(sc.brake, sc.duration + 1e-3),
        wind=rep(sc.wind, sc.duration + 1e-3), mu=rep(sc.mu, dist), grade=rep(sc.grade, dist),
        cruise=cruise, events=())


OLD_PLANT = """
import dataclasses, statistics, time
from clutchcal.sim import MODEL_ERRORS, TRUE_VEHICLE
from clutchcal.sim.plant import integrate
from clutchcal.sim.scenarios import PROVING_GROUND
sc = dataclasses.replace(PROVING_GROUND, duration={seconds})
ts = []
for _ in range({repeat}):
    t0 = time.perf_counter(); integrate(sc, TRUE_VEHICLE, MODEL_ERRORS)
    ts.append(time.perf_counter() - t0)
print(statistics.median(ts))
"""


def old_plant_time(commit: str, seconds: float, repeat: int) -> float | None:
    """Median seconds of the old pure-Python plant over ``seconds`` of proving-ground."""
    root = Path(__file__).resolve().parents[1]
    with tempfile.TemporaryDirectory() as tmp:
        arch = subprocess.run(["git", "-C", str(root), "archive", commit, "clutchcal"],
                              capture_output=True)
        if arch.returncode != 0:
            return None
        subprocess.run(["tar", "-x", "-C", tmp], input=arch.stdout, check=True)
        out = subprocess.run([sys.executable, "-c", OLD_PLANT.format(
            seconds=seconds, repeat=repeat)], cwd=tmp, capture_output=True, text=True)
        return float(out.stdout) if out.returncode == 0 else None


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--hours", type=float, default=1.0)
    ap.add_argument("--ref-seconds", type=float, default=10.0)
    ap.add_argument("--old-commit", default="6cb8ce2",
                    help="a commit with the pure-Python plant")
    args = ap.parse_args()
    tv, err = TRUE_VEHICLE, MODEL_ERRORS

    t0 = time.perf_counter()
    integrate(dataclasses.replace(PROVING_GROUND, duration=0.01), tv, err)
    print(f"loading the compiled loop: {time.perf_counter() - t0:.2f} s (once per process)")

    short = dataclasses.replace(PROVING_GROUND, duration=args.ref_seconds)
    ref = median_time(lambda: integrate(short, tv, err, compiled=False), max(1, args.repeat // 2))
    fast = median_time(lambda: integrate(short, tv, err), args.repeat)
    ref_h = ref * 3600 / args.ref_seconds
    print(f"first {args.ref_seconds:g} s of proving-ground: compiled {fast * 1e3:.1f} ms "
          f"({fast * 3600 / args.ref_seconds:.2f} s per simulated hour); the same step as "
          f"Python {ref:.2f} s ({ref_h:.0f} s/h, {ref / fast:.0f}x)")
    old = old_plant_time(args.old_commit, args.ref_seconds, max(1, args.repeat // 2))
    if old is not None:
        old_h = old * 3600 / args.ref_seconds
        print(f"  the old pure-Python plant ({args.old_commit}): {old:.2f} s ({old_h:.0f} s/h, "
              f"{old / fast:.0f}x the compiled one)")

    for name, sc in SCENARIOS.items():
        plant = median_time(lambda: integrate(sc, tv, err), args.repeat)
        logged = median_time(lambda: simulate(dataclasses.replace(sc, description=str(
            time.perf_counter())), seed=2), args.repeat)  # a new scenario: not cached
        print(f"{name:15s} {sc.duration:6.0f} s: plant {plant:6.3f} s "
              f"({sc.duration / plant:5.0f}x real time), plant + sensors at 100 Hz "
              f"{logged:6.3f} s")

    long = repeated(PROVING_GROUND, args.hours)
    hours = long.duration / 3600
    plant = median_time(lambda: integrate(long, tv, err), args.repeat)
    print(f"{long.name} ({hours:.2f} h): plant {plant:.2f} s = {plant / hours:.2f} s per "
          f"simulated hour ({ref_h / (plant / hours):.0f}x the Python step)")
    for rate in (100.0, 1000.0):
        t = median_time(lambda: simulate(dataclasses.replace(long, description=str(
            time.perf_counter())), seed=2, rate=rate), max(1, args.repeat // 2))
        print(f"  plant + sensors at {rate:g} Hz: {t:.2f} s = {t / hours:.2f} s per hour")


if __name__ == "__main__":
    main()
