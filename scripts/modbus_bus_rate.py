#!/usr/bin/env python3
"""The Modbus RTU bus budget, computed and measured (docs/modbus.md, "Bus budget").

Makes a pseudo-terminal pair (socat), starts pymodbus's RTU server on one end with N
units (tests/integration/modbus_server.py, the example site's raw signals), and runs
`inclino run` on the other with N devices polled at a given rate; prints the budget
inclino computed at the start and the poll rate it reached.

  python3 scripts/modbus_bus_rate.py [--devices 32] [--baud 19200] [--poll-hz 1.2]
                                     [--seconds 30] [--inclino target/debug/inclino]

A pseudo-terminal moves bytes as fast as the processes at its ends (the baud rate set on
it is not enforced), so the measured rate is bounded by the bus budget only on a real
line; on a pty it shows what the server and the poller sustain.
"""

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
COLUMNS = ["a1", "a2", "a3", "m1", "m2", "m3", "temp_c"]


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--devices", type=int, default=32)
    p.add_argument("--baud", type=int, default=19200)
    p.add_argument("--poll-hz", type=float, default=1.2)
    p.add_argument("--seconds", type=float, default=30.0)
    p.add_argument("--inclino", default=os.path.join(ROOT, "target/debug/inclino"))
    a = p.parse_args()
    d = tempfile.mkdtemp(prefix="modbus-bus-")
    tty_a, tty_b = os.path.join(d, "ttyA"), os.path.join(d, "ttyB")
    socat = subprocess.Popen(
        ["socat", f"pty,raw,echo=0,link={tty_a}", f"pty,raw,echo=0,link={tty_b}"]
    )
    while not (os.path.exists(tty_a) and os.path.exists(tty_b)):
        time.sleep(0.05)
    sensors = os.path.join(ROOT, "config/example/sensors")
    units = []
    site = [f'[site]\nname = "modbus-bus-{os.getpid()}"\n']
    for i in range(1, a.devices + 1):
        site.append(f'[[channels]]\nid = {i}\nsensor = "{sensors}/INC-000{(i - 1) % 4 + 1}.toml"\n')
    site.append('[[stages]]\ntype = "orientation"\n')
    site.append(
        f'[source]\ntype = "modbus"\ntransport = "rtu"\ndevice = "{tty_a}"\nbaud = {a.baud}\n'
        'parity = "none"\ntimeout_ms = 200\n'
    )
    for i in range(1, a.devices + 1):
        regs = {c: {"address": 2 * k, "table": "input", "type": "float32"} for k, c in enumerate(COLUMNS)}
        units.append({"unit": i, "channel": i, "source_channel": (i - 1) % 4 + 1, "registers": regs})
        site.append(f"[[source.devices]]\nunit = {i}\nchannel = {i}\npoll_hz = {a.poll_hz}\n")
        for c, r in regs.items():
            site.append(f'registers.{c} = {{ address = {r["address"]}, table = "input", type = "float32" }}\n')
    with open(os.path.join(d, "site.toml"), "w") as f:
        f.write("".join(site))
    with open(os.path.join(d, "map.json"), "w") as f:
        json.dump({"units": units}, f)
    server = subprocess.Popen(
        [
            sys.executable,
            os.path.join(ROOT, "tests/integration/modbus_server.py"),
            "--map", os.path.join(d, "map.json"),
            "--raw", os.path.join(ROOT, "config/example/raw.csv"),
            "--serial", tty_b, "--baud", str(a.baud), "--parity", "N",
        ],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
    )
    assert server.stdout.readline().strip() == "ready"
    run = subprocess.run(
        [a.inclino, "run", "--no-rerun", "--quiet", "--duration", str(a.seconds),
         "--config", os.path.join(d, "site.toml")],
        capture_output=True,
        text=True,
    )
    server.kill()
    socat.kill()
    if run.returncode != 0:
        sys.exit(run.stderr)
    budget = [l for l in run.stderr.splitlines() if "bus budget" in l]
    print(budget[0].replace("[inclino] ", "computed: ") if budget else "no budget line")
    answered = [int(m) for m in re.findall(r"polls \d+ = answered (\d+)", run.stdout)]
    wall = float(re.search(r"inclino run: ([\d.]+) s", run.stdout).group(1))
    total = sum(answered)
    print(
        f"measured: {len(answered)} devices asked {a.poll_hz} Hz each for {wall:.1f} s: "
        f"{total} polls answered, {total / wall / len(answered):.3f} Hz a device, "
        f"{total / wall:.1f} polls/s on the bus"
    )
    for line in run.stdout.splitlines():
        if "modbus unit 1 " in line:
            print("unit 1:", line.strip())


if __name__ == "__main__":
    main()
