"""A webhook receiver for the notifier's tests: a real HTTP server (Python's http.server)
that accepts POSTs, honours the Idempotency-Key header as Stripe's and GitHub's receivers
are told to, and records what it saw, one JSON line a request, synced:

    {"event": "accepted",  "key": ..., "body": {...}}   first time this key came
    {"event": "duplicate", "key": ...}                  the key again: answered 200, not acted on

The record outlives the process: a restarted receiver reads it and still knows every key.

    python3 webhook_receiver.py --port 0 --record rec.jsonl --ready port.txt [--hang-after N]

--ready: the port is written there once listening. --hang-after N: the request that makes
N+1 accepted keys is recorded, then never answered (the connection held until the process
is killed): a notifier killed meanwhile cannot know it was delivered.
"""

import argparse
import json
import os
import sys
import threading
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer


def main() -> int:
    p = argparse.ArgumentParser()
    p.add_argument("--port", type=int, default=0)
    p.add_argument("--record", required=True)
    p.add_argument("--ready")
    p.add_argument("--hang-after", type=int)
    a = p.parse_args()

    lock = threading.Lock()
    accepted = set()
    if os.path.exists(a.record):
        with open(a.record) as f:
            for line in f:
                if line.endswith("\n"):
                    r = json.loads(line)
                    if r["event"] == "accepted":
                        accepted.add(r["key"])
    record = open(a.record, "a")

    def write(entry) -> None:
        record.write(json.dumps(entry) + "\n")
        record.flush()
        os.fsync(record.fileno())

    class Handler(BaseHTTPRequestHandler):
        def do_POST(self) -> None:
            length = int(self.headers.get("Content-Length", "0"))
            raw = self.rfile.read(length)
            key = self.headers.get("Idempotency-Key")
            try:
                body = json.loads(raw)
            except ValueError:
                body = None
            if not key or body is None or body.get("idempotency_key") != key:
                self.answer(400, {"error": "an Idempotency-Key header equal to the body's idempotency_key is required"})
                return
            hang = False
            with lock:
                if key in accepted:
                    write({"event": "duplicate", "key": key})
                    status = "duplicate"
                else:
                    accepted.add(key)
                    write({"event": "accepted", "key": key, "body": body})
                    status = "accepted"
                    hang = a.hang_after is not None and len(accepted) == a.hang_after + 1
            if hang:
                threading.Event().wait()
            self.answer(200, {"status": status})

        def answer(self, code: int, obj) -> None:
            out = json.dumps(obj).encode()
            self.send_response(code)
            self.send_header("Content-Type", "application/json")
            self.send_header("Content-Length", str(len(out)))
            self.end_headers()
            self.wfile.write(out)

        def log_message(self, format, *args) -> None:  # noqa: A002 - the base class's name
            pass

    ThreadingHTTPServer.daemon_threads = True
    ThreadingHTTPServer.allow_reuse_address = True
    server = ThreadingHTTPServer(("127.0.0.1", a.port), Handler)
    if a.ready:
        tmp = a.ready + ".tmp"
        with open(tmp, "w") as f:
            f.write(f"{server.server_address[1]}\n")
        os.replace(tmp, a.ready)
    try:
        server.serve_forever()
    except KeyboardInterrupt:
        pass
    return 0


if __name__ == "__main__":
    sys.exit(main())
