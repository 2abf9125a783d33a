"""A Python subscriber for a site's results: writes the results CSV, like
`inclino subscribe`. Needs only the `iceoryx2` package (pip install iceoryx2==0.10.0).

    python3 plugins/python/subscribe.py --site default --output results.csv --count 640
"""

import argparse
import ctypes
import math
import os
import sys
import time

import iceoryx2 as iox2

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from inclino_types import BatchHeader, OrientationSample, samples  # noqa: E402

COLUMNS = [
    "zenith_deg", "azimuth_deg", "sighting_deg", "heading_deg", "tilt1_deg", "tilt2_deg",
    "gravity_g", "field_nt", "dip_deg",
]
FLAGS = ["near_vertical", "anomaly", "anomaly_corrected", "gravity", "gap", "invalid_input", "tilt_rate", "external_missed"]


def number(x: float) -> str:
    # repr() is Python's shortest round-trip form, as Rust's `{}` is for f64.
    return "" if not math.isfinite(x) else repr(x)


def main() -> int:
    p = argparse.ArgumentParser()
    p.add_argument("--site", required=True)
    p.add_argument("--output", required=True)
    p.add_argument("--count", type=int)
    p.add_argument("--duration", type=float)
    p.add_argument("--ready-file")
    a = p.parse_args()

    node = iox2.NodeBuilder.new().create(iox2.ServiceType.Ipc)
    service = (
        node.service_builder(iox2.ServiceName.new(f"inclino/{a.site}/orientation"))
        .publish_subscribe(iox2.Slice[OrientationSample])
        .user_header(BatchHeader)
        .open()
    )
    subscriber = service.subscriber_builder().create()
    wakeups = node.service_builder(iox2.ServiceName.new(f"inclino/{a.site}/orientation")).event().open()
    listener = wakeups.listener_builder().create()
    if a.ready_file:
        with open(a.ready_file, "w") as f:
            f.write("ready\n")

    received = 0
    next_batch = {}
    missed = 0
    # A restarted pipeline publishes again up to a checkpoint interval of results: a result
    # whose seq is not newer than the channel's last while its time does not go on was
    # kept already (a seq stepping back while time goes on is a restarted source).
    newest = {}
    repeats = 0
    start = time.monotonic()
    tmp = a.output + ".partial"
    with open(tmp, "w") as out:
        out.write("channel,t_s," + ",".join(c if c != "gravity_g" else "gravity" for c in COLUMNS) + ",flags\n")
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
                missed += max(0, header.batch_seq - expected)
                next_batch[header.source_id] = header.batch_seq + 1
                for s in batch:
                    last = newest.get(s.channel)
                    if last is not None and s.seq <= last[0] and not s.t_s > last[1]:
                        repeats += 1
                        continue
                    newest[s.channel] = (s.seq, s.t_s if last is None or s.t_s > last[1] else last[1])
                    flags = "|".join(w for i, w in enumerate(FLAGS) if s.flags & (1 << i))
                    out.write(f"{s.channel},{number(s.t_s)}," + ",".join(number(getattr(s, c)) for c in COLUMNS) + f",{flags}\n")
                received += len(batch)
                del sample
            if a.count is not None and received >= a.count:
                break
            if a.duration is not None and time.monotonic() - start >= a.duration:
                break
    os.replace(tmp, a.output)
    print(f"received {received} samples; missed {missed} batches; repeats dropped {repeats}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
