"""A raw archive (raw/1 Arrow IPC files) of a raw samples CSV played K times, time and
sequence numbers going on as `inclino replay --loop K` does: a large archive for timing
`inclino reprocess` and `inclino query` without storing one in the repository.

    python3 scripts/raw_archive_loop.py config/example/raw.csv K OUT_DIR [ROWS_PER_FILE]
"""

import csv
import math
import os
import sys

import numpy as np
import pyarrow as pa
import pyarrow.ipc as ipc

F64 = ["a1", "a2", "a3", "m1", "m2", "m3", "w1", "w2", "w3", "temp_c"]


def main():
    src, loops, out = sys.argv[1], int(sys.argv[2]), sys.argv[3]
    per_file = int(sys.argv[4]) if len(sys.argv) > 4 else 4_000_000
    rows = list(csv.DictReader(open(src)))
    ch = np.array([int(r["channel"]) for r in rows], dtype=np.uint32)
    t = np.array([float(r["t_s"]) for r in rows])
    cols = {c: np.array([float(r[c]) if r.get(c) not in (None, "") else math.nan for r in rows]) for c in F64}
    flags = np.where(np.isnan(cols["a1"]), 32, 0).astype(np.uint32)
    seq = np.zeros(len(rows), dtype=np.uint64)
    counts = {}
    for i, c in enumerate(ch):
        seq[i] = counts.get(c, 0)
        counts[c] = seq[i] + 1
    steps = []
    for c in counts:
        tc = t[ch == c]
        if len(tc) > 1:
            steps.append((tc[-1] - tc[0]) / (len(tc) - 1))
    period = (t.max() - t.min()) + min(steps)
    last_seq = np.array([counts[c] for c in ch], dtype=np.uint64)
    schema = pa.schema(
        [("channel", pa.uint32(), False), ("seq", pa.uint64(), False), ("t_s", pa.float64(), False),
         ("flags", pa.uint32(), False)] + [(c, pa.float64(), False) for c in F64],
        metadata={"inclino.archive": "raw/1"},
    )
    os.makedirs(out, exist_ok=True)
    index, written, w, path = 0, 0, None, None
    for k in range(loops):
        if w is None:
            path = os.path.join(out, f"raw-{index:06d}-{t[0] + k * period:.3f}.arrow")
            w = ipc.new_file(path, schema)
        arrays = [pa.array(ch), pa.array(seq + np.uint64(k) * last_seq), pa.array(t + k * period),
                  pa.array(flags)] + [pa.array(cols[c]) for c in F64]
        w.write_batch(pa.record_batch(arrays, schema=schema))
        written += len(rows)
        if written >= per_file:
            w.close()
            w, written, index = None, 0, index + 1
    if w is not None:
        w.close()
    print("samples", loops * len(rows), "files", index + (1 if written else 0))


main()
