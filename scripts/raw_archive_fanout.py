"""A large raw archive (raw/1 Arrow IPC files) for timing `inclino reprocess` and
`inclino query` on a many-channel site without storing one in the repository: a raw
samples CSV fanned out to N channels as `inclino replay --channels N` (and so
`inclino bench`) fans a recording out (output channel i replays the recording's channel
number (i - 1) mod k, k its distinct channels in order), looped as `replay --loop`
(time and sequence numbers going on), plus the site file of the N channels (channel i
with the sensor file of the channel it replays).

    python3 scripts/raw_archive_fanout.py config/example/site.toml config/example/raw.csv \
        N LOOPS OUT_DIR SITE_OUT.toml [FIRST_LOOP]

FIRST_LOOP (default 0) starts at that loop, so a long archive can be written and
reprocessed a part at a time.
"""

import csv
import math
import os
import re
import sys

import numpy as np
import pyarrow as pa
import pyarrow.ipc as ipc

F64 = ["a1", "a2", "a3", "m1", "m2", "m3", "w1", "w2", "w3", "temp_c"]


def site_file(site_in, n, k_ids, out):
    text = open(site_in).read()
    head, rest = text.split("[[channels]]", 1)
    blocks = ("[[channels]]" + rest).split("[[stages]]", 1)
    chans, stages = blocks[0], "[[stages]]" + blocks[1]
    # The sensor (and installation azimuth) of each source channel.
    by_id = {}
    for block in chans.split("[[channels]]")[1:]:
        cid = int(re.search(r"^id = (\d+)", block, re.M).group(1))
        by_id[cid] = re.sub(r"^id = \d+.*$", "", block, flags=re.M).strip()
    base = os.path.dirname(os.path.abspath(site_in))
    lines = [head.replace('name = "example-foundation"', f'name = "fanout-{n}"')]
    for i in range(1, n + 1):
        src = k_ids[(i - 1) % len(k_ids)]
        body = by_id[src].replace('sensor = "sensors/', f'sensor = "{base}/sensors/')
        lines.append(f"[[channels]]\nid = {i}\n{body}\n\n")
    lines.append(stages)
    open(out, "w").write("".join(lines))


def main():
    site_in, src, n, loops, out, site_out = sys.argv[1:7]
    n, loops = int(n), int(loops)
    first = int(sys.argv[7]) if len(sys.argv) > 7 else 0
    rows = list(csv.DictReader(open(src)))
    ch = np.array([int(r["channel"]) for r in rows], dtype=np.uint32)
    t = np.array([float(r["t_s"]) for r in rows])
    cols = {c: np.array([float(r[c]) if r.get(c) not in (None, "") else math.nan for r in rows]) for c in F64}
    ids = sorted(set(ch.tolist()))
    k = len(ids)
    site_file(site_in, n, ids, site_out)
    # Fan out: output channel i gets the rows of source channel ids[(i - 1) % k].
    idx_of = {c: j for j, c in enumerate(ids)}
    src_j = np.array([idx_of[c] for c in ch])
    out_ch, out_row = [], []
    for i in range(1, n + 1):
        r = np.nonzero(src_j == (i - 1) % k)[0]
        out_ch.append(np.full(len(r), i, dtype=np.uint32))
        out_row.append(r)
    out_ch = np.concatenate(out_ch)
    out_row = np.concatenate(out_row)
    order = np.lexsort((out_ch, t[out_row]))
    out_ch, out_row = out_ch[order], out_row[order]
    ot = t[out_row]
    # Sequence numbers per output channel, going on across loops.
    seq = np.zeros(len(out_ch), dtype=np.uint64)
    per = np.zeros(n + 1, dtype=np.uint64)
    for j, c in enumerate(out_ch):
        seq[j] = per[c]
        per[c] += 1
    last_seq = per[out_ch]
    flags = np.where(np.isnan(cols["a1"][out_row]), 32, 0).astype(np.uint32)
    steps = [(t[ch == c][-1] - t[ch == c][0]) / (np.sum(ch == c) - 1) for c in ids if np.sum(ch == c) > 1]
    period = (t.max() - t.min()) + min(steps)
    schema = pa.schema(
        [("channel", pa.uint32(), False), ("seq", pa.uint64(), False), ("t_s", pa.float64(), False),
         ("flags", pa.uint32(), False)] + [(c, pa.float64(), False) for c in F64],
        metadata={"inclino.archive": "raw/1"},
    )
    os.makedirs(out, exist_ok=True)
    fixed = [pa.array(out_ch), None, None, pa.array(flags)] + [pa.array(cols[c][out_row]) for c in F64]
    per_file = 4_000_000
    w, written, files = None, 0, 0
    for kk in range(first, first + loops):
        if w is None:
            path = os.path.join(out, f"raw-{kk:06d}-{ot[0] + kk * period:.3f}.arrow")
            w = ipc.new_file(path, schema)
            files += 1
        arrays = list(fixed)
        arrays[1] = pa.array(seq + np.uint64(kk) * last_seq)
        arrays[2] = pa.array(ot + kk * period)
        w.write_batch(pa.record_batch(arrays, schema=schema))
        written += len(out_ch)
        if written >= per_file:
            w.close()
            w, written = None, 0
    if w is not None:
        w.close()
    print("samples", loops * len(out_ch), "files", files, "period", period)


main()
