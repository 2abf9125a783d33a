#!/usr/bin/env python3
"""Reads a Rerun recording (.rrd) back with the official SDK and prints its rows as JSON
lines, one row of one chunk a line:

    {"entity": "/series/tilt1_deg", "time_ns": 1797200840100000000,
     "components": {"Scalars:scalars": [0.12, ...]}}

`time_ns` is the `sample_time` timeline (nanoseconds; null for static rows); components
are the chunk's data columns by their Rerun names (lists of values; fixed-size items such
as 3D positions come as lists; NaN as null).

Usage: rrd_read.py FILE.rrd [--entity PREFIX ...] [--blueprint]

Used by tests/integration/rerun.rs to compare a recording with the pipeline's results;
rerun-sdk 0.36 has no `rr.dataframe`, so this goes through `rerun.experimental.RrdReader`,
which yields every chunk as an Arrow record batch.
"""

import argparse
import json
import math
import sys

import pyarrow as pa
import rerun.experimental as rre

TIMELINE = "sample_time"


def plain(v):
    """JSON-safe: NaN and infinities become null."""
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, (list, tuple)):
        return [plain(x) for x in v]
    if isinstance(v, dict):
        return {k: plain(x) for k, x in v.items()}
    if isinstance(v, bytes):
        return v.hex()
    return v


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("rrd")
    ap.add_argument("--entity", action="append", default=[], help="entity path prefix")
    ap.add_argument("--blueprint", action="store_true", help="read the blueprint instead")
    args = ap.parse_args()
    reader = rre.RrdReader(args.rrd)
    store = None
    if args.blueprint:
        blueprints = reader.blueprints()
        if not blueprints:
            sys.exit(f"{args.rrd}: no blueprint in the file")
        store = blueprints[0]
    out = sys.stdout
    for chunk in reader.stream(store=store):
        rb = chunk.to_record_batch()
        meta = rb.schema.metadata or {}
        entity = meta.get(b"rerun:entity_path", b"").decode()
        if args.entity and not any(entity.startswith(p) for p in args.entity):
            continue
        times = None
        data = {}
        for i, field in enumerate(rb.schema):
            fmeta = field.metadata or {}
            kind = fmeta.get(b"rerun:kind", b"").decode()
            if kind == "index" and field.name == TIMELINE:
                col = rb.column(i)
                times = col.cast(pa.int64()).to_pylist()
            elif kind == "data":
                data[field.name] = rb.column(i).to_pylist()
        for r in range(rb.num_rows):
            row = {
                "entity": entity,
                "time_ns": times[r] if times is not None else None,
                "components": {k: plain(v[r]) for k, v in data.items() if v[r] is not None},
            }
            out.write(json.dumps(row, allow_nan=False))
            out.write("\n")


if __name__ == "__main__":
    main()
