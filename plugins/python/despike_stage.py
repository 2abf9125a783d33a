"""An out-of-process stage in Python: a despiker.

Configure it in the site file after `orientation`:

    [[stages]]
    type = "external"
    name = "despike"       # services inclino/<site>/stage/despike/request|response
    timeout_ms = 200

then run it beside the pipeline (it serves until SIGINT/SIGTERM):

    python3 plugins/python/despike_stage.py --site <site> [--threshold-deg 0.05]

Per channel it keeps the last three zenith angles; a sample further than the threshold
from the median of itself and its two predecessors is a spike: it is not silently
replaced but reported as a failed reading (flag `invalid_input`, zenith and tilts
emptied), so alarm logic downstream never acts on it.
"""

import argparse
import ctypes
import math
import os
import sys

import iceoryx2 as iox2

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from inclino_types import BatchHeader, OrientationSample, samples  # noqa: E402

INVALID_INPUT = 1 << 5


def main() -> int:
    p = argparse.ArgumentParser()
    p.add_argument("--site", required=True)
    p.add_argument("--name", default="despike")
    p.add_argument("--threshold-deg", type=float, default=0.05)
    p.add_argument("--ready-file")
    a = p.parse_args()

    base = f"inclino/{a.site}/stage/{a.name}"
    node = iox2.NodeBuilder.new().create(iox2.ServiceType.Ipc)

    def pubsub(name):
        return (
            node.service_builder(iox2.ServiceName.new(name))
            .publish_subscribe(iox2.Slice[OrientationSample])
            .user_header(BatchHeader)
            .open()
        )

    requests = pubsub(f"{base}/request").subscriber_builder().create()
    request_wakeups = node.service_builder(iox2.ServiceName.new(f"{base}/request")).event().open().listener_builder().create()
    replies = (
        pubsub(f"{base}/response")
        .publisher_builder()
        .initial_max_slice_len(4096)
        .allocation_strategy(iox2.AllocationStrategy.PowerOfTwo)
        .create()
    )
    reply_wakeups = node.service_builder(iox2.ServiceName.new(f"{base}/response")).event().open().notifier_builder().create()
    if a.ready_file:
        with open(a.ready_file, "w") as f:
            f.write("ready\n")

    history = {}
    spikes = 0
    served = 0
    size = ctypes.sizeof(OrientationSample)
    try:
        while True:
            request_wakeups.timed_wait(iox2.Duration.from_millis(100))
            while True:
                sample = requests.receive()
                if sample is None:
                    break
                header, batch = samples(sample, OrientationSample)
                n = len(batch)
                out = replies.loan_slice_uninit(n)
                ctypes.memmove(out.payload_ptr, ctypes.addressof(batch), n * size)
                reply = (OrientationSample * n).from_address(out.payload_ptr)
                for s in reply:
                    z = s.zenith_deg
                    if not math.isfinite(z):
                        continue
                    h = history.setdefault(s.channel, [])
                    if len(h) == 2:
                        median = sorted(h + [z])[1]
                        if abs(z - median) > a.threshold_deg:
                            spikes += 1
                            s.flags |= INVALID_INPUT
                            s.zenith_deg = s.tilt1_deg = s.tilt2_deg = math.nan
                            continue  # a spike does not enter the history
                    h.append(z)
                    del h[:-2]
                out.user_header().contents.batch_seq = header.batch_seq
                out.user_header().contents.source_id = header.source_id
                out.user_header().contents.sample_count = n
                out.assume_init().send()
                reply_wakeups.notify()
                served += 1
                del sample
    except (iox2.ListenerWaitError, KeyboardInterrupt):
        pass
    print(f"served {served} batches; {spikes} spikes")
    return 0


if __name__ == "__main__":
    sys.exit(main())
