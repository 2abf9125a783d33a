"""A Modbus server for the integration tests (tests/integration/modbus.rs): pymodbus's
server, TCP or RTU, holding the register images of known raw signals.

Each unit serves the rows of one channel of a raw samples CSV (the known signals), encoded
by its register map (the same map the site file gives inclino): data type, word order,
scale and offset. A poll is the unit's requests from one of its "first" requests (the
request it was asked first) to the next: each one advances the unit to its next row, so a
poll never mixes two rows. `--expected` writes what a correct reader decodes from those
rows (every float32 rounded, every integer quantised) as a raw samples CSV for `inclino
process`.

Faults come as lines on standard input:
  silence U       unit U stops answering (its requests are ignored: the client times out)
  answer U        unit U answers again
  busy U N        the next N polls of unit U are answered with exception 6 (device busy)
  corrupt U N     the next N responses to unit U have a damaged CRC (RTU)
  stats           prints one JSON line: per unit, polls answered, exceptions, corrupted
Prints "ready" once it listens.

Usage:
  modbus_server.py --map MAP.json --raw RAW.csv --expected OUT.csv --rows N
  modbus_server.py --map MAP.json --raw RAW.csv (--port P | --serial DEV --baud B)
"""

import argparse
import asyncio
import csv
import json
import struct
import sys
import threading

COLUMNS = ["a1", "a2", "a3", "m1", "m2", "m3", "w1", "w2", "w3", "temp_c", "tilt1_deg", "tilt2_deg"]
FORMATS = {
    "int16": (">h", 1),
    "uint16": (">H", 1),
    "int32": (">i", 2),
    "uint32": (">I", 2),
    "float32": (">f", 2),
    "float64": (">d", 4),
}
RANGES = {
    "int16": (-32768, 32767),
    "uint16": (0, 65535),
    "int32": (-(2**31), 2**31 - 1),
    "uint32": (0, 2**32 - 1),
}


def encode(value, spec):
    """The registers holding `value`, and the value a correct reader decodes from them."""
    ty = spec["type"]
    fmt, words = FORMATS[ty]
    scale = spec.get("scale", 1.0)
    offset = spec.get("offset", 0.0)
    if ty.startswith("float"):
        packed = struct.pack(fmt, value if scale == 1.0 and offset == 0.0 else (value - offset) / scale)
    else:
        lo, hi = RANGES[ty]
        n = round((value - offset) / scale)
        packed = struct.pack(fmt, min(max(n, lo), hi))
    regs = [int.from_bytes(packed[2 * i : 2 * i + 2], "big") for i in range(words)]
    decoded = float(struct.unpack(fmt, packed)[0]) * scale + offset
    if spec.get("word_order", "big") == "little":
        regs.reverse()
    return regs, decoded


def load_rows(raw_path, channel):
    with open(raw_path, newline="") as f:
        rows = [r for r in csv.DictReader(f) if int(r["channel"]) == channel]
    if not rows:
        sys.exit(f"modbus_server: no rows of channel {channel} in {raw_path}")
    return rows


class Unit:
    def __init__(self, unit_map, raw_path):
        self.id = unit_map["unit"]
        self.channel = unit_map["channel"]
        self.registers = unit_map["registers"]
        self.rows = load_rows(raw_path, unit_map.get("source_channel", self.channel))
        size = {"holding": 0, "input": 0}
        for spec in self.registers.values():
            end = spec["address"] + FORMATS[spec["type"]][1]
            size[spec["table"]] = max(size[spec["table"]], end)
        self.size = {k: max(v, 1) for k, v in size.items()}
        self.row = -1
        self.first = None
        self.silent = False
        self.busy = 0
        self.corrupt = 0
        self.answered = 0
        self.exceptions = 0
        self.corrupted = 0
        self.ignored = 0

    def image(self, k):
        """(holding, input) registers of row k, and the decoded values."""
        row = self.rows[k % len(self.rows)]
        regs = {t: [0] * n for t, n in self.size.items()}
        decoded = {}
        for col in COLUMNS:
            spec = self.registers.get(col)
            if spec is None:
                continue
            words, value = encode(float(row[col]), spec)
            a = spec["address"]
            regs[spec["table"]][a : a + len(words)] = words
            decoded[col] = value
        return regs, decoded


def write_expected(units, rows, path):
    cols = [c for c in COLUMNS if any(c in u.registers for u in units)]
    with open(path, "w", newline="") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(["channel", "t_s"] + cols)
        for k in range(rows):
            for u in units:
                _, decoded = u.image(k)
                w.writerow([u.channel, f"{k * 0.1:.1f}"] + [repr(decoded[c]) if c in decoded else "" for c in cols])


def serve(units, args):
    from pymodbus.constants import ExcCodes
    from pymodbus.exceptions import NoSuchIdException
    from pymodbus.simulator import DataType, SimData, SimDevice

    lock = threading.Lock()

    def make_action(u):
        async def action(function_code, start_address, address, count, registers, values):
            with lock:
                if u.silent:
                    u.ignored += 1
                    # The server ignores an unknown unit (ignore_missing_devices): no answer.
                    raise NoSuchIdException(u.id)
                key = (function_code, address, count)
                if u.first is None:
                    u.first = key
                if key == u.first:
                    u.row += 1
                    if u.busy > 0:
                        u.busy -= 1
                        u.exceptions += 1
                        return ExcCodes.DEVICE_BUSY
                    u.answered += 1
                image, _ = u.image(max(u.row, 0))
                table = "holding" if function_code == 3 else "input"
                src = image[table]
                registers[: len(src)] = src
                return None

        return action

    devices = []
    for u in units:
        devices.append(
            SimDevice(
                id=u.id,
                simdata=(
                    [SimData(0, values=False, datatype=DataType.BITS)],
                    [SimData(0, values=False, datatype=DataType.BITS)],
                    [SimData(0, count=u.size["holding"], values=0, datatype=DataType.REGISTERS)],
                    [SimData(0, count=u.size["input"], values=0, datatype=DataType.REGISTERS)],
                ),
                action=make_action(u),
            )
        )
    by_id = {u.id: u for u in units}

    def trace_packet(sending, data):
        if not sending or not data:
            return data
        with lock:
            u = by_id.get(data[0]) if args.serial else None
            if u is not None and u.corrupt > 0:
                u.corrupt -= 1
                u.corrupted += 1
                return data[:-1] + bytes([data[-1] ^ 0xFF])
        return data

    def commands():
        for line in sys.stdin:
            parts = line.split()
            if not parts:
                continue
            with lock:
                if parts[0] == "stats":
                    stats = {
                        str(u.id): {
                            "answered": u.answered,
                            "exceptions": u.exceptions,
                            "corrupted": u.corrupted,
                            "ignored": u.ignored,
                        }
                        for u in units
                    }
                    print(json.dumps(stats), flush=True)
                    continue
                u = by_id[int(parts[1])]
                if parts[0] == "silence":
                    u.silent = True
                elif parts[0] == "answer":
                    u.silent = False
                elif parts[0] == "busy":
                    u.busy += int(parts[2])
                elif parts[0] == "corrupt":
                    u.corrupt += int(parts[2])
            print(f"ok {line.strip()}", flush=True)

    threading.Thread(target=commands, daemon=True).start()

    async def main():
        from pymodbus.server import ModbusSerialServer, ModbusTcpServer

        if args.serial:
            from pymodbus import FramerType

            server = ModbusSerialServer(
                devices,
                framer=FramerType.RTU,
                port=args.serial,
                baudrate=args.baud,
                parity=args.parity,
                stopbits=1,
                bytesize=8,
                ignore_missing_devices=True,
                trace_packet=trace_packet,
            )
        else:
            server = ModbusTcpServer(
                devices,
                address=("127.0.0.1", args.port),
                ignore_missing_devices=True,
                trace_packet=trace_packet,
            )
        await server.serve_forever(background=True)
        print("ready", flush=True)
        await asyncio.Event().wait()

    asyncio.run(main())


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--map", required=True)
    p.add_argument("--raw", required=True)
    p.add_argument("--expected")
    p.add_argument("--rows", type=int, default=0)
    p.add_argument("--port", type=int)
    p.add_argument("--serial")
    p.add_argument("--baud", type=int, default=19200)
    p.add_argument("--parity", default="E")
    args = p.parse_args()
    with open(args.map) as f:
        units = [Unit(m, args.raw) for m in json.load(f)["units"]]
    if args.expected:
        write_expected(units, args.rows, args.expected)
        return
    serve(units, args)


if __name__ == "__main__":
    main()
