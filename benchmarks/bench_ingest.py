"""Ingest throughput: CAN decode, candump text, MCAP JSON/protobuf/ROS 2, CSV. A script,
not a test.

    /work/venv/bin/python benchmarks/bench_ingest.py [--frames 1000000] [--repeat 5]

Reports medians over ``--repeat`` runs, with references measured in the same run:
cantools' per-frame ``decode`` (the naive baseline), pyarrow's bare CSV reader and a
numpy ``a*b+c`` pass over the same number of samples (the floor), pyarrow's JSON
reader over the bare MCAP payloads, the per-line candump parser (the vectorized one's
reference).
"""

from __future__ import annotations

import argparse
import json
import tempfile
import warnings
from pathlib import Path

import numpy as np
from _timing import median_time



def bench_can(n: int, repeat: int) -> None:
    import cantools

    from clutchcal.ingest.can import (
        decode_frames,
        format_candump,
        frames_from_lists,
        parse_candump,
    )
    from clutchcal.ingest.dbc import load_dbc, project_dbc_path

    rng = np.random.default_rng(0)
    db = load_dbc([project_dbc_path()])
    msgs = list(db.messages.values())
    k = rng.integers(0, len(msgs), n)
    data = rng.integers(0, 256, (n, 8), dtype=np.uint8)
    data[:, 0] &= 0xFC  # CC_AUX multiplexer 0 ... 1 only
    data[:, 0] |= rng.integers(0, 2, n).astype(np.uint8)
    ids = np.array([m.frame_id for m in msgs], np.uint32)[k]
    ext = np.array([m.extended for m in msgs])[k]
    from clutchcal.ingest.can import Frames
    buf = np.zeros((n, 16), np.uint8)
    buf[:, :8] = data
    frames = Frames(np.arange(n) * 1e-4, ids, ext, np.full(n, 8, np.int16), buf,
                    np.zeros(n, bool))
    t_np = median_time(lambda: decode_frames(frames, db), repeat)
    cdb = cantools.database.load_file(project_dbc_path())
    by_id = {(m.frame_id, m.is_extended_frame): m for m in cdb.messages}
    m_sub = min(n, 50_000)
    payloads = [data[i].tobytes() for i in range(m_sub)]
    keys = list(zip(ids[:m_sub].tolist(), ext[:m_sub].tolist()))

    def per_frame():
        for key, p in zip(keys, payloads):
            by_id[key].decode(p, decode_choices=False)

    t_ct = median_time(per_frame, max(1, repeat // 2)) * n / m_sub
    print(f"CAN decode, {n} frames, {len(msgs)} IDs: numpy {n / t_np / 1e6:.2f} M frames/s "
          f"({t_np * 1e3:.0f} ms); cantools per frame {n / t_ct / 1e3:.0f} k frames/s; "
          f"ratio {t_ct / t_np:.0f}x")
    m_txt = min(n, 300_000)
    sub = frames_from_lists(frames.time[:m_txt], ids[:m_txt], ext[:m_txt],
                            payloads[:m_sub] * (m_txt // m_sub + 1), np.zeros(m_txt, bool))
    text = format_candump(Frames(sub.time, sub.ids, sub.extended, sub.length[:m_txt],
                                 sub.data[:m_txt], sub.fd))
    import io

    from clutchcal.ingest.can import parse_candump_lines, read_frames
    from clutchcal.ingest.candump import _candump_line

    lines = text.splitlines()
    t_parse = median_time(lambda: parse_candump(io.StringIO(text)), repeat)
    with tempfile.TemporaryDirectory() as d:
        q = Path(d) / "bench.log"
        q.write_text(text)
        t_file = median_time(lambda q=q: read_frames(q, "candump"), repeat)
    t_old = median_time(lambda: parse_candump_lines(io.StringIO(text)), max(1, repeat // 2))
    t_line = median_time(lambda: [_candump_line(x) for x in lines], max(1, repeat // 2))
    print(f"candump text parse, {m_txt} lines: vectorized {m_txt / t_parse / 1e6:.2f} M lines/s "
          f"({t_parse * 1e3:.0f} ms, from a str), {m_txt / t_file / 1e6:.2f} M lines/s "
          f"({t_file * 1e3:.0f} ms, from the file); same run: per-line parser "
          f"(parse_candump_lines) {m_txt / t_old / 1e3:.0f} k lines/s, ratio "
          f"{t_old / t_parse:.1f}x (file {t_old / t_file:.1f}x); bare _candump_line calls "
          f"{m_txt / t_line / 1e3:.0f} k lines/s")


def bench_mcap(n: int, repeat: int, tmp: Path) -> None:
    from mcap.writer import Writer

    from clutchcal.ingest.mcap_read import read_mcap_sources

    p = tmp / "bench.mcap"
    rng = np.random.default_rng(1)
    with open(p, "wb") as f:
        w = Writer(f)
        w.start()
        sid = w.register_schema("s", "jsonschema", b"{}")
        cid = w.register_channel("/bench/powertrain", "json", sid)
        vals = rng.normal(size=(n, 4)).tolist()
        for i in range(n):
            ns = i * 1_000_000
            a, b, c, d = vals[i]
            w.add_message(cid, log_time=ns, publish_time=ns, data=json.dumps(
                {"engine": {"speed": a, "torque": b}, "motor": {"speed": c, "torque": d},
                 "brake": i % 7 == 0}).encode())
        w.finish()
    t = median_time(lambda: read_mcap_sources(p), repeat)
    import pyarrow as pa
    import pyarrow.json as pajson
    payloads = b"\n".join(json.dumps(
        {"engine": {"speed": a, "torque": b}, "motor": {"speed": c, "torque": d},
         "brake": i % 7 == 0}).encode() for i, (a, b, c, d) in enumerate(vals))
    t_pa = median_time(lambda: pajson.read_json(pa.py_buffer(payloads)), repeat)
    x, y, z = (rng.normal(size=n * 5) for _ in range(3))
    t_floor = median_time(lambda: x * y + z, repeat)
    print(f"MCAP JSON, {n} messages ({p.stat().st_size / 1e6:.0f} MB): "
          f"{n / t / 1e3:.0f} k msg/s ({t * 1e3:.0f} ms); same run: pyarrow read_json "
          f"of the bare payloads {n / t_pa / 1e3:.0f} k msg/s ({t_pa / t:.2f}x our "
          f"time), numpy a*b+c over the {n * 5} values {t_floor * 1e3:.1f} ms")
    from clutchcal.ingest.mcap_write import write_mcap
    from clutchcal.signals import Log

    m = min(n, 100_000)
    tt = np.arange(m) * 1e-3
    log = Log(tt, {"engine_speed": rng.normal(size=m), "motor_speed": rng.normal(size=m),
                   "engine_torque_nominal": rng.normal(size=m),
                   "motor_torque": rng.normal(size=m), "gear": np.full(m, 3.0),
                   "brake_active": (rng.random(m) < 0.5).astype(float)}, source="b")
    for enc in ("protobuf", "ros2"):
        q = write_mcap(log, tmp / f"b_{enc}.mcap", encoding=enc)
        msgs = 2 * m  # two topics
        t_e = median_time(lambda: read_mcap_sources(q), repeat)
        print(f"MCAP {enc}, {msgs} messages ({q.stat().st_size / 1e6:.0f} MB): "
              f"{msgs / t_e / 1e3:.0f} k msg/s ({t_e * 1e3:.0f} ms)")


def bench_csv(rows: int, repeat: int, tmp: Path) -> None:
    import pandas as pd
    import pyarrow.csv as pacsv

    from clutchcal.ingest import read_log

    rng = np.random.default_rng(2)
    t = np.arange(rows) * 1e-3
    cols = {"t [s]": t}
    for name in ("EngSpd", "EmSpd", "WhlFL", "WhlFR", "EngTq", "EmTq", "gear", "brk"):
        cols[name] = rng.normal(100, 10, rows)
    p = tmp / "bench.csv"
    pd.DataFrame(cols).to_csv(p, index=False, float_format="%.9g")
    size = p.stat().st_size
    cmap = {"signals": {"time": {"source": "t [s]", "unit": "s"},
                        "engine_speed": {"source": "EngSpd", "unit": "rpm"},
                        "motor_speed": {"source": "EmSpd", "unit": "1/min"},
                        "wheel_speed": {"expr": "(WhlFL + WhlFR) / 2", "unit": "km/h"},
                        "engine_torque_nominal": {"source": "EngTq"},
                        "motor_torque": {"source": "EmTq"}}}
    t_log = median_time(lambda: read_log(p, channel_map=cmap), repeat)
    t_pa = median_time(lambda: pacsv.read_csv(p), repeat)
    a, b, c = (rng.normal(size=rows * len(cols)) for _ in range(3))
    t_floor = median_time(lambda: a * b + c, repeat)
    print(f"CSV, {rows} rows x {len(cols)} columns ({size / 1e6:.0f} MB): read_log with a map "
          f"{size / t_log / 1e6:.0f} MB/s ({t_log * 1e3:.0f} ms); bare pyarrow read_csv "
          f"{size / t_pa / 1e6:.0f} MB/s (read_log at {t_pa / t_log:.2f}x of it); numpy "
          f"a*b+c over the same samples {t_floor * 1e3:.1f} ms")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=1_000_000)
    ap.add_argument("--messages", type=int, default=300_000)
    ap.add_argument("--rows", type=int, default=1_000_000)
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    warnings.simplefilter("ignore")
    with tempfile.TemporaryDirectory() as d:
        bench_can(args.frames, args.repeat)
        bench_mcap(args.messages, args.repeat, Path(d))
        bench_csv(args.rows, args.repeat, Path(d))


if __name__ == "__main__":
    main()
