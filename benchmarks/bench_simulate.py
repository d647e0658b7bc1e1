"""How long the built-in scenarios take to simulate (plant at 1 kHz, log at 100 Hz).

Run: ``python benchmarks/bench_simulate.py [--repeat 5]``. Prints the median wall time
of a fresh (uncached) integration per scenario, and the simulated-to-wall time ratio.
"""

from __future__ import annotations

import argparse
import statistics
import time

from clutchcal.sim import MODEL_ERRORS, TRUE_VEHICLE, simulate
from clutchcal.sim.plant import integrate
from clutchcal.sim.scenarios import SCENARIOS


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    for name, sc in SCENARIOS.items():
        times = []
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            integrate(sc, TRUE_VEHICLE, MODEL_ERRORS)
            times.append(time.perf_counter() - t0)
        simulate(name, seed=1)  # fills the plant cache
        t0 = time.perf_counter()
        simulate(name, seed=2)  # cached plant: sensors only
        sens = time.perf_counter() - t0
        med = statistics.median(times)
        print(f"{name:15s} {sc.duration:6.0f} s simulated: plant {med:6.2f} s median "
              f"of {args.repeat} ({sc.duration / med:5.1f}x real time), "
              f"sensors {sens * 1e3:5.1f} ms")


if __name__ == "__main__":
    main()
