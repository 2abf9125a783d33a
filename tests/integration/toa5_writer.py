"""A stand-in for a Campbell logger's data file output (LoggerNet / CRBasic TableFile):
writes a TOA5 file row by row at a fixed rate, each row in two writes (the first half,
a pause, the rest with its CRLF line end) so that a reader sees partial last lines; at row
`rotate_at` renames the file to `<name>.1.backup` (what LoggerNet does when the table
definitions change) and starts a new one with a fresh header and record numbers from 0.

Row k: TIMESTAMP 2026-12-13 00:00:00 + k/10 s, AccX = k, AccY = -k/8, AccZ = 1 + k/1024
(exact binary fractions), PTemp 14.5.

usage: toa5_writer.py FILE ROWS RATE_HZ ROTATE_AT PROGRESS_FILE
"""

import datetime
import os
import sys
import time

path, rows, rate, rotate_at, progress = (
    sys.argv[1],
    int(sys.argv[2]),
    float(sys.argv[3]),
    int(sys.argv[4]),
    sys.argv[5],
)

HEADER = (
    '"TOA5","Station","CR1000X","1234","CR1000X.Std.04","CPU:incl.CR1X","5678","Incl"\r\n'
    '"TIMESTAMP","RECORD","AccX","AccY","AccZ","PTemp"\r\n'
    '"TS","RN","V","V","V","Deg C"\r\n'
    '"","","Smp","Smp","Smp","Smp"\r\n'
)
T0 = datetime.datetime(2026, 12, 13, 0, 0, 0)


def new_file():
    f = open(path, "w", newline="")
    f.write(HEADER)
    f.flush()
    return f


f = new_file()
record = 0
start = time.monotonic()
for k in range(rows):
    if k == rotate_at:
        f.close()
        os.rename(path, path + ".1.backup")
        f = new_file()
        record = 0
    due = start + k / rate
    now = time.monotonic()
    if due > now:
        time.sleep(due - now)
    t = T0 + datetime.timedelta(milliseconds=100 * k)
    stamp = t.strftime("%Y-%m-%d %H:%M:%S")
    if t.microsecond:
        stamp += ".%d" % (t.microsecond // 100000)
    line = '"%s",%d,%r,%r,%r,14.5\r\n' % (stamp, record, float(k), -k / 8, 1 + k / 1024)
    half = len(line) // 2
    f.write(line[:half])
    f.flush()
    time.sleep(0.01)
    f.write(line[half:])
    f.flush()
    record += 1
    with open(progress + ".tmp", "w") as p:
        p.write("%d\n" % (k + 1))
    os.replace(progress + ".tmp", progress)
f.close()
