"""A Python subscriber for a site's results and events: writes the results CSV and the
events CSV exactly as `inclino subscribe` does (same columns, flags, numbers, repeat
rule), from results_schema.json beside it, which `inclino schema` generates. Needs only
the `iceoryx2` package (pip install iceoryx2==0.10.0).

    python3 plugins/python/subscribe.py --site default --output results.csv --events events.csv --count 640

Started before the pipeline, it waits for the site's services (saying so once) until
--duration, or --wait-s when given, runs out.
"""

import argparse
import decimal
import json
import math
import os
import sys
import time

import iceoryx2 as iox2

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from inclino_types import BatchHeader, EventSample, OrientationSample, samples  # noqa: E402

with open(os.path.join(os.path.dirname(os.path.abspath(__file__)), "results_schema.json")) as _f:
    SCHEMA = json.load(_f)

FLAGS = sorted((f["bit"], f["word"]) for f in SCHEMA["flags"])
LEVELS = {level["code"]: level["name"] for level in SCHEMA["alarm_levels"]}
KINDS = {k["code"]: k["name"] for k in SCHEMA["event_kinds"]}
MIN_DIGITS = SCHEMA["min_significant_digits"]
ARCSEC_PER_DEG = SCHEMA["arcsec_per_deg"]
LEVEL_NONE = SCHEMA["alarm_level_none"]


def shortest(x: float) -> str:
    """Rust's `{}` of an f64: the shortest round-trip digits, never an exponent, no `.0`."""
    text = format(decimal.Decimal(repr(x)), "f")
    return text[:-2] if text.endswith(".0") else text


def number(x: float) -> str:
    """A results CSV number: shortest form padded to the minimum significant digits."""
    if not math.isfinite(x):
        return ""
    text = shortest(x)
    digits = [c for c in text if c.isdigit()]
    first = next((i for i, d in enumerate(digits) if d != "0"), None)
    significant = 1 if first is None else len(digits) - first
    if significant < MIN_DIGITS:
        if "." not in text:
            text += "."
        text += "0" * (MIN_DIGITS - significant)
    return text


def flag_words(bits: int) -> str:
    return SCHEMA["flag_separator"].join(w for b, w in FLAGS if bits & (1 << b))


def mm_per_m(deg: float) -> float:
    return 1000.0 * math.tan(math.radians(deg))


def alarm_level(code: int) -> str:
    return "" if code == LEVEL_NONE else LEVELS.get(code, "")


PRINT = {
    "int": str,
    "number": number,
    "flags": flag_words,
    "mm_per_m": lambda v: number(mm_per_m(v)),
    "arcsec": lambda v: number(v * ARCSEC_PER_DEG),
    "alarm_level": alarm_level,
}
COLUMNS = [(c["name"], c["field"], PRINT[c["print"]]) for c in SCHEMA["results_columns"]]


def row(s) -> str:
    return ",".join(p(getattr(s, field)) for _, field, p in COLUMNS) + "\n"


def event_row(e) -> str:
    cells = [shortest(e.t_s) if math.isfinite(e.t_s) else rust_nonfinite(e.t_s), str(e.seq), str(e.channel),
             KINDS.get(e.kind, SCHEMA["event_kind_unknown"]), str(e.level)]
    cells += [shortest(v) if math.isfinite(v) else "" for v in e.values]
    return ",".join(cells) + "\n"


def rust_nonfinite(x: float) -> str:
    return "NaN" if math.isnan(x) else ("inf" if x > 0 else "-inf")


class Repeats:
    """The schema's `repeat_rule`: a restarted pipeline publishes again what it had."""

    def __init__(self):
        self.positions = {}
        self.dropped = 0

    def is_new(self, channel, seq, t_s) -> bool:
        p = self.positions.get(channel)
        if p is None:
            self.positions[channel] = (seq, t_s)
            return True
        if seq <= p[0] and not t_s > p[1]:
            self.dropped += 1
            return False
        self.positions[channel] = (seq, t_s if t_s > p[1] else p[1])
        return True


class EventRepeats:
    """An event published again is the same in every field; remembered for a window."""

    def __init__(self, window):
        self.seen = set()
        self.order = []
        self.window = window
        self.dropped = 0

    def is_new(self, e) -> bool:
        key = (e.t_s.hex() if math.isfinite(e.t_s) else repr(e.t_s), e.seq, e.channel, e.kind, e.level,
               tuple(v.hex() if math.isfinite(v) else repr(v) for v in e.values))
        if key in self.seen:
            self.dropped += 1
            return False
        self.seen.add(key)
        self.order.append(key)
        if len(self.order) > self.window:
            self.seen.discard(self.order.pop(0))
        return True


def open_services(node, site, element):
    name = iox2.ServiceName.new(f"inclino/{site}/{element}")
    payload = OrientationSample if element == "orientation" else EventSample
    service = (node.service_builder(name).publish_subscribe(iox2.Slice[payload])
               .user_header(BatchHeader).open())
    subscriber = service.subscriber_builder().create()
    listener = node.service_builder(name).event().open().listener_builder().create()
    return subscriber, listener


def wait_for_site(node, site, deadline):
    """Opens the site's services, waiting for a pipeline to create them; None at the deadline."""
    told = False
    while True:
        try:
            return open_services(node, site, "orientation"), open_services(node, site, "events")
        except Exception as e:  # the binding's open errors have no common base class
            if "DoesNotExist" not in repr(e) and "DoesNotExist" not in str(type(e)):
                raise
            if not told:
                print(f"subscribe.py: no pipeline publishes inclino/{site}/orientation yet; waiting for it",
                      file=sys.stderr)
                told = True
            if deadline is not None and time.monotonic() >= deadline:
                return None
            time.sleep(0.2)


def main() -> int:
    p = argparse.ArgumentParser()
    p.add_argument("--site", required=True)
    p.add_argument("--output", required=True)
    p.add_argument("--events")
    p.add_argument("--count", type=int)
    p.add_argument("--duration", type=float)
    p.add_argument("--ready-file")
    a = p.parse_args()

    start = time.monotonic()
    node = iox2.NodeBuilder.new().create(iox2.ServiceType.Ipc)
    deadline = None if a.duration is None else start + a.duration
    opened = wait_for_site(node, a.site, deadline)
    if opened is None:
        print(f"subscribe.py: no pipeline published inclino/{a.site}/orientation within {a.duration} s; nothing written",
              file=sys.stderr)
        return 1
    (subscriber, listener), (event_sub, _) = opened
    if a.ready_file:
        with open(a.ready_file, "w") as f:
            f.write("ready\n")

    received = 0
    next_batch = {}
    missed = 0
    repeats = Repeats()
    event_repeats = EventRepeats(SCHEMA["event_repeat_window"])
    events = [SCHEMA["events_header"] + "\n"]
    tmp = a.output + ".partial"
    with open(tmp, "w") as out:
        out.write(",".join(name for name, _, _ in COLUMNS) + "\n")
        while True:
            try:
                listener.timed_wait(iox2.Duration.from_millis(100))
            except iox2.ListenerWaitError:
                break
            while True:
                sample = subscriber.receive()
                if sample is None:
                    break
                header, batch = samples(sample, OrientationSample)
                expected = next_batch.get(header.source_id, header.batch_seq)
                if header.batch_seq < expected:
                    # Sent again for a subscriber not yet connected: had it already.
                    del sample
                    continue
                missed += max(0, header.batch_seq - expected)
                next_batch[header.source_id] = header.batch_seq + 1
                for s in batch:
                    if repeats.is_new(s.channel, s.seq, s.t_s):
                        out.write(row(s))
                received += len(batch)
                del sample
            while True:
                sample = event_sub.receive()
                if sample is None:
                    break
                _, batch = samples(sample, EventSample)
                for e in batch:
                    if event_repeats.is_new(e):
                        events.append(event_row(e))
                del sample
            if a.count is not None and received - repeats.dropped >= a.count:
                break
            if a.duration is not None and time.monotonic() - start >= a.duration:
                break
    os.replace(tmp, a.output)
    if a.events:
        with open(a.events + ".partial", "w") as f:
            f.write("".join(events))
        os.replace(a.events + ".partial", a.events)
    print(f"received {received} samples; missed {missed} batches; repeats dropped {repeats.dropped}; "
          f"events repeated dropped {event_repeats.dropped}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
