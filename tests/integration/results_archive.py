"""Reads results archives (inclino record --results, inclino reprocess) back with pyarrow
AND DuckDB, independently of inclino's own reader, and checks them.

  results_archive.py read DIR                 every row, schema and types; prints counts
  results_archive.py same DIR_A DIR_B         the two archives hold the same rows, to the bit
  results_archive.py csv DIR RESULTS.csv EVENTS.csv SCHEMA.json
                                              the archive holds every row of the subscriber's
                                              CSVs once, each value equal, and nothing else
"""

import csv
import glob
import json
import math
import os
import struct
import sys

import duckdb
import pyarrow as pa
import pyarrow.parquet as pq

RESULT_F64 = [
    "zenith_deg", "azimuth_deg", "sighting_deg", "heading_deg", "tilt1_deg", "tilt2_deg",
    "gravity_g", "field_nt", "dip_deg", "true_azimuth_deg", "gyro_azimuth_deg", "temp_c",
    "zenith_sd_deg", "azimuth_sd_deg", "sighting_sd_deg", "tilt1_change_deg",
    "tilt2_change_deg", "tilt_change_deg", "tilt_change_direction_deg",
    "tilt_change_rate_deg_per_day", "displacement_mm",
]
RESULTS = [("channel", "uint32"), ("seq", "uint64"), ("t_s", "double"), ("flags", "uint32")] + [
    (c, "double") for c in RESULT_F64
] + [("alarm_level", "uint32")]
EVENTS = [("channel", "uint32"), ("seq", "uint64"), ("t_s", "double"), ("kind", "uint32"),
          ("level", "uint32")] + [(f"value{i}", "double") for i in range(1, 7)]
DUCK = {"uint32": "UINTEGER", "uint64": "UBIGINT", "double": "DOUBLE"}


def files(d, kind):
    fs = sorted(glob.glob(os.path.join(d, "*", f"{kind}-*.parquet")))
    for f in fs:
        day = os.path.basename(os.path.dirname(f))
        assert len(day) == 10 and day[4] == "-" and day[7] == "-", f
        assert os.stat(f).st_mode & 0o777 == 0o600, f
    left = glob.glob(os.path.join(d, "*", "*.partial"))
    assert not left, left
    return fs


def bits(v):
    """A cell as something compared to the bit (floats by their bytes)."""
    return struct.pack("<d", v) if isinstance(v, float) else v


def read(d, kind, columns):
    """The rows of every file of `kind`, read by pyarrow and by DuckDB; asserts the two
    agree row for row, and the schema and types are the documented ones."""
    fs = files(d, kind)
    if not fs:
        return []
    tables = [pq.read_table(f) for f in fs]
    for f, t in zip(fs, tables):
        assert [(x.name, str(x.type)) for x in t.schema] == columns, (f, t.schema)
        meta = t.schema.metadata or {}
        assert meta.get(b"inclino.archive") == (b"results/1" if kind == "results" else b"events/1"), meta
        assert all(not x.nullable for x in t.schema), t.schema
        crcs = pq.ParquetFile(f).metadata.metadata[b"inclino.row_group_crc32"].split(b",")
        assert len(crcs) == pq.ParquetFile(f).metadata.num_row_groups, f
        # Every row of the file is of its folder's day (UTC).
        day = os.path.basename(os.path.dirname(f))
        import datetime
        for t_s in (t.column("t_s")[0].as_py(), t.column("t_s")[-1].as_py()):
            assert datetime.datetime.fromtimestamp(math.floor(t_s), datetime.timezone.utc).strftime("%Y-%m-%d") == day, (f, t_s)
    t = pa.concat_tables(tables)
    names = [c for c, _ in columns]
    arrow_rows = list(zip(*[t.column(c).to_pylist() for c in names]))
    con = duckdb.connect()
    described = con.execute(f"DESCRIBE SELECT * FROM read_parquet({fs!r})").fetchall()
    assert [(r[0], r[1]) for r in described] == [(c, DUCK[ty]) for c, ty in columns], described
    duck_rows = con.execute(f"SELECT * FROM read_parquet({fs!r})").fetchall()
    assert len(duck_rows) == len(arrow_rows) == t.num_rows
    key = lambda r: tuple(bits(v) for v in r)
    a = sorted(map(key, arrow_rows))
    b = sorted(map(key, duck_rows))
    assert a == b, "pyarrow and DuckDB read different rows"
    return arrow_rows


def main():
    what = sys.argv[1]
    if what == "read":
        r = read(sys.argv[2], "results", RESULTS)
        e = read(sys.argv[2], "events", EVENTS)
        print("results", len(r), "events", len(e), "files", len(files(sys.argv[2], "results")))
    elif what == "same":
        for kind, cols in (("results", RESULTS), ("events", EVENTS)):
            a = sorted(tuple(bits(v) for v in r) for r in read(sys.argv[2], kind, cols))
            b = sorted(tuple(bits(v) for v in r) for r in read(sys.argv[3], kind, cols))
            assert len(a) == len(b), (kind, len(a), len(b))
            diff = sum(1 for x, y in zip(a, b) if x != y)
            assert diff == 0, f"{kind}: {diff} of {len(a)} rows differ"
            print(kind, len(a), "equal")
    elif what == "csv":
        d, results_csv, events_csv, schema_path = sys.argv[2:6]
        schema = json.load(open(schema_path))
        flag_bit = {f["word"]: f["bit"] for f in schema["flags"]}
        level = {l["name"]: l["code"] for l in schema["alarm_levels"]}
        direct = [(c["name"], c["field"]) for c in schema["results_columns"] if c["print"] == "number"]
        rows = read(d, "results", RESULTS)
        names = [c for c, _ in RESULTS]
        by = {}
        for r in rows:
            k = (r[0], struct.pack("<d", r[2]))
            assert k not in by, f"channel {r[0]} t_s {r[2]} is in the archive twice"
            by[k] = dict(zip(names, r))
        n = 0
        for c in csv.DictReader(open(results_csv)):
            k = (int(c["channel"]), struct.pack("<d", float(c["t_s"])))
            assert k in by, f"channel {k[0]} t_s {c['t_s']} of the CSV is not in the archive"
            a = by[k]
            for col, field in direct:
                cell = c[col]
                if cell == "":
                    assert not math.isfinite(a[field]), (k, col, a[field])
                else:
                    assert a[field] == float(cell), (k, col, a[field], cell)
            fl = 0
            for w in filter(None, c["flags"].split("|")):
                fl |= 1 << flag_bit[w]
            assert a["flags"] == fl, (k, a["flags"], c["flags"])
            want = level[c["alarm_level"]] if c["alarm_level"] else schema["alarm_level_none"]
            assert a["alarm_level"] == want, (k, a["alarm_level"], c["alarm_level"])
            n += 1
        assert n == len(by), f"the CSV has {n} rows, the archive {len(by)}"
        ev = read(d, "events", EVENTS)
        kinds = {k["code"]: k["name"] for k in schema["event_kinds"]}
        fin = lambda v: v if math.isfinite(v) else None
        got = sorted(
            (e[2], e[1], e[0], kinds.get(e[3], "unknown"), e[4]) + tuple(fin(v) for v in e[5:])
            for e in ev
        )
        want = []
        for c in list(csv.reader(open(events_csv)))[1:]:
            want.append(
                (float(c[0]), int(c[1]), int(c[2]), c[3], int(c[4]))
                + tuple(float(x) if x else None for x in c[5:11])
            )
        want.sort(key=lambda r: tuple((x is None, x) for x in r))
        got.sort(key=lambda r: tuple((x is None, x) for x in r))
        assert got == want, f"events: archive {len(got)}, CSV {len(want)}"
        print("rows", n, "events", len(ev))
    elif what == "query":
        # The aggregates of `inclino query` (its CSV) against DuckDB's own over every file.
        d, out_csv, every, cols, chans, t0, t1 = sys.argv[2:9]
        every = float(every)
        fs = files(d, "results")
        con = duckdb.connect()
        got = {}
        for r in csv.DictReader(open(out_csv)):
            got[(int(r["channel"]), float(r["start_s"]), r["column"])] = r
        want = {}
        for col in cols.split(","):
            q = f"""SELECT channel, floor(t_s / {every!r}) * {every!r} AS start, count({col}),
                avg({col}), min({col}), max({col}), quantile_cont({col}, 0.95)
                FROM read_parquet({fs!r})
                WHERE isfinite({col}) AND channel IN ({chans}) AND t_s >= {t0} AND t_s < {t1}
                GROUP BY ALL"""
            for ch, start, n, mean, lo, hi, p95 in con.execute(q).fetchall():
                want[(ch, start, col)] = (n, mean, lo, hi, p95)
        assert set(got) == set(want), (sorted(set(got) ^ set(want))[:5], len(got), len(want))
        close = lambda a, b: abs(a - b) <= 1e-12 * max(abs(a), abs(b)) + 1e-300
        for k, (n, mean, lo, hi, p95) in want.items():
            g = got[k]
            assert int(g["count"]) == n, (k, g, n)
            assert float(g["min"]) == lo and float(g["max"]) == hi, (k, g, lo, hi)
            assert close(float(g["mean"]), mean), (k, g["mean"], mean)
            assert close(float(g["p95"]), p95), (k, g["p95"], p95)
        print("aggregates", len(want), "equal")
    else:
        raise SystemExit(f"unknown check {what}")


main()
