"""Wall time of whole ``clutchcal`` commands, fresh processes, against pandas in the same run.

    python benchmarks/bench_end_to_end.py [--repeat 5] [--hour-repeat N] [--csv-repeat 1]
                                          [--log HOUR.parquet] [--before TREE]

The 1 h log (3.6 M samples at 1 kHz, ``time`` and the 21 signals of the simulator, 22
float64 columns, 65 MB of Parquet) is made once per run, unless ``--log`` names one
made before: the ``proving-ground`` scenario simulated at 1 kHz (180 s, 180 001
samples) tiled 20 times end to end and cut to 3.6 M rows, with ``time`` rewritten as
one uniform 1 ms raster (so the log is one segment; the signals jump where one copy
meets the next), written by ``pyarrow.parquet.write_table`` with its defaults.

Timed, each as a fresh process (``python -m clutchcal`` from this tree), the rounds
interleaved so that the machine's noise falls on all of them alike, medians (of
``--repeat`` rounds; the 1 h Parquet jobs ``--hour-repeat`` rounds, the 1 h CSV ones
``--csv-repeat``):

- the references: ``python -c pass``; ``import numpy, pandas``; pandas reading the 1 h
  log and writing it back (``read_parquet`` + ``to_parquet``, and + ``to_csv`` with
  the float format of clutchcal's CSV, ``--csv-repeat`` times: it takes minutes);
- ``clutchcal estimate HOUR.parquet -o out.parquet`` with every estimator, and with
  ``--only`` the six of §3 (no Kalman filter or smoother); ``-o out.csv``
  ``--csv-repeat`` times;
- ``clutchcal estimate sample_logs/proving-ground.csv -o e.csv`` (180 s at 100 Hz);
- ``clutchcal estimate --only forward -o f.csv`` (the built-in scenario, simulated);
- ``clutchcal --help`` and ``--version``;

and with ``--before TREE`` (another source tree, e.g. ``git archive COMMIT | tar -x -C
TREE``) every ``clutchcal`` command again from that tree, in the same rounds.

Not a test: the machine is noisy; quote the ratios to the references of the same run.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PY = sys.executable
SIX = "nominal_raw,nominal_scaled,forward,forward_feedforward,reverse,combined"


def make_hour_log(path: Path, hours: float = 1.0) -> None:
    """The 1 h log described in the module docstring."""
    sys.path.insert(0, str(ROOT))
    import numpy as np
    import pyarrow as pa
    import pyarrow.parquet as pq

    from clutchcal.sim import simulate

    base = simulate("proving-ground", seed=1, rate=1000.0)
    n = int(round(hours * 3600 * 1000))
    reps = -(-n // len(base))
    cols = {"time": np.arange(n) * 1e-3}
    cols.update({k: np.tile(v, reps)[:n] for k, v in base.signals.items()})
    pq.write_table(pa.table(cols), path)


def run(args: list[str], cwd: Path = ROOT) -> float:
    """Seconds of wall time of one fresh process (which must succeed)."""
    t0 = time.perf_counter()
    r = subprocess.run(args, cwd=cwd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                       text=True)
    dt = time.perf_counter() - t0
    if r.returncode != 0:
        raise SystemExit(f"failed ({r.returncode}): {' '.join(args)}\n{r.stderr}")
    return dt


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--hour-repeat", type=int, default=None,
                    help="rounds of the 1 h Parquet jobs (default: --repeat)")
    ap.add_argument("--csv-repeat", type=int, default=1,
                    help="rounds of the 1 h CSV outputs (pandas' takes minutes)")
    ap.add_argument("--log", type=Path, default=None,
                    help="the 1 h Parquet log (made here, and kept, if it does not exist)")
    ap.add_argument("--before", type=Path, default=None,
                    help="also time the clutchcal commands from this source tree")
    a = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="clutchcal-e2e-"))
    log = a.log or tmp / "hour.parquet"
    if not log.exists():
        t0 = time.perf_counter()
        make_hour_log(log)
        print(f"made {log} ({log.stat().st_size / 1e6:.0f} MB) in "
              f"{time.perf_counter() - t0:.1f} s")
    cc = [PY, "-m", "clutchcal"]
    short = str(ROOT / "sample_logs" / "proving-ground.csv")
    pd_rw = ("import pandas as pd, sys; df = pd.read_parquet(sys.argv[1]); "
             "df.to_parquet(sys.argv[2], index=False)")
    pd_rw_csv = ("import pandas as pd, sys; df = pd.read_parquet(sys.argv[1]); "
                 "df.to_csv(sys.argv[2], index=False, float_format='%.9g')")
    jobs = {
        "python -c pass": [PY, "-c", "pass"],
        "import numpy, pandas": [PY, "-c", "import numpy, pandas"],
        "pandas read_parquet + to_parquet (1 h)": [PY, "-c", pd_rw, str(log),
                                                   str(tmp / "pd.parquet")],
        "estimate 1 h -o .parquet": cc + ["estimate", str(log), "-o",
                                          str(tmp / "e.parquet"), "--force"],
        "estimate 1 h -o .parquet --only (six of §3)": cc + [
            "estimate", str(log), "-o", str(tmp / "s.parquet"), "--force", "--only", SIX],
        "estimate proving-ground.csv -o e.csv": cc + ["estimate", short, "-o",
                                                      str(tmp / "e.csv"), "--force"],
        "estimate --only forward (built-in)": cc + ["estimate", "--only", "forward", "-o",
                                                    str(tmp / "f.csv"), "--force"],
        "clutchcal --help": cc + ["--help"],
        "clutchcal --version": cc + ["--version"],
    }
    csv_jobs = {
        "pandas read_parquet + to_csv (1 h)": [PY, "-c", pd_rw_csv, str(log),
                                               str(tmp / "pd.csv")],
        "estimate 1 h -o .csv": cc + ["estimate", str(log), "-o", str(tmp / "e1.csv"),
                                      "--force"],
        "estimate 1 h -o .csv --only (six of §3)": cc + [
            "estimate", str(log), "-o", str(tmp / "s1.csv"), "--force", "--only", SIX],
    }
    trees = [(ROOT, "")] + ([(a.before.resolve(), " [before]")] if a.before else [])
    for tree, _ in trees:   # the compiled kernels' cache
        run(cc + ["estimate", short, "-o", str(tmp / "warm.csv"), "--force"], tree)

    def variants(table):
        for name, args in table.items():
            for tree, tag in trees if args[:3] == cc else trees[:1]:
                yield name + tag, args, tree

    hour = {k: v for k, v in jobs.items() if "1 h" in k}
    rest = {k: v for k, v in jobs.items() if k not in hour}
    rounds = [(a.repeat, list(variants(rest))),
              (a.repeat if a.hour_repeat is None else a.hour_repeat, list(variants(hour))),
              (a.csv_repeat, list(variants(csv_jobs)))]
    times: dict[str, list[float]] = {n: [] for _, vs in rounds for n, _, _ in vs}
    for i in range(max(count for count, _ in rounds)):
        for count, vs in rounds:
            for name, args, tree in vs:
                if i < count:
                    times[name].append(run(args, tree))
        print(f"round {i + 1} done", file=sys.stderr)
    med = {k: statistics.median(v) for k, v in times.items() if v}
    print("\nmedians, wall seconds, fresh processes:")
    for k, v in med.items():
        print(f"  {k:48s} {v:7.2f} s   ({len(times[k])} runs: "
              + ", ".join(f"{t:.2f}" for t in times[k]) + ")")
    ref = med["pandas read_parquet + to_parquet (1 h)"]
    print("\nratios:")
    print(f"  estimate 1 h -o .parquet / pandas read+write       "
          f"{med['estimate 1 h -o .parquet'] / ref:.2f}x (all estimators)")
    print(f"  estimate 1 h -o .parquet --only six / pandas        "
          f"{med['estimate 1 h -o .parquet --only (six of §3)'] / ref:.2f}x")
    if "estimate 1 h -o .csv" in med:
        refc = med["pandas read_parquet + to_csv (1 h)"]
        print(f"  estimate 1 h -o .csv / pandas read+to_csv           "
              f"{med['estimate 1 h -o .csv'] / refc:.2f}x (all); --only six "
              f"{med['estimate 1 h -o .csv --only (six of §3)'] / refc:.2f}x")
    base = med["import numpy, pandas"]
    print(f"  estimate proving-ground.csv / import numpy, pandas  "
          f"{med['estimate proving-ground.csv -o e.csv'] / base:.2f}x")
    print(f"  clutchcal --help / python -c pass                  "
          f"{med['clutchcal --help'] / med['python -c pass']:.2f}x")
    if a.before:
        print("\nbefore -> now:")
        for k in med:
            if k + " [before]" in med:
                print(f"  {k:48s} {med[k + ' [before]']:7.2f} s -> {med[k]:7.2f} s")


if __name__ == "__main__":
    main()
