#!/usr/bin/env python3
"""Screenshot of a Rerun recording in the Rerun web viewer, in headless Chromium.

Not part of the test setup: it needs Debian's chromium and the websocket-client package
(for the DevTools protocol), besides rerun-sdk:

    apt-get install -y chromium
    pip install rerun-sdk==0.36.3 websocket-client==1.8.0
    python3 scripts/screenshot.py FILE.rrd docs/rerun-default-site.png [--wait-s 60] [--click X,Y]

It serves the file with `rerun --serve-web` (the viewer's own web build, from the
rerun-sdk package), opens it in headless Chromium with software WebGL (SwiftShader),
waits until the page has drawn, and saves a PNG of the window.
"""

import argparse
import base64
import json
import os
import socket
import subprocess
import sys
import tempfile
import time
import urllib.parse
import urllib.request

import websocket


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_http(url, limit_s):
    start = time.time()
    while time.time() - start < limit_s:
        try:
            with urllib.request.urlopen(url, timeout=2) as r:
                return r.read()
        except OSError:
            time.sleep(0.3)
    sys.exit(f"{url} did not answer within {limit_s} s")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("rrd")
    ap.add_argument("png")
    ap.add_argument("--wait-s", type=float, default=60.0, help="time the viewer gets to draw")
    ap.add_argument("--width", type=int, default=1800)
    ap.add_argument("--height", type=int, default=1000)
    ap.add_argument(
        "--click", action="append", default=[], help="X,Y to click (in page pixels) before the capture, e.g. a tab"
    )
    args = ap.parse_args()

    import rerun_cli

    rerun = os.path.join(os.path.dirname(rerun_cli.__file__), "rerun")
    env = dict(os.environ, RERUN_ANALYTICS="off")
    web_port, grpc_port, devtools_port = free_port(), free_port(), free_port()
    server = subprocess.Popen(
        [rerun, "--serve-web", args.rrd, "--web-viewer-port", str(web_port), "--port", str(grpc_port)],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    profile = tempfile.mkdtemp(prefix="inclino-chromium-")
    browser = None
    try:
        wait_http(f"http://127.0.0.1:{web_port}/", 30)
        proxy = urllib.parse.quote(f"rerun+http://127.0.0.1:{grpc_port}/proxy", safe="")
        page_url = f"http://127.0.0.1:{web_port}/?url={proxy}"
        browser = subprocess.Popen(
            [
                "chromium",
                "--headless=new",
                "--no-sandbox",
                "--disable-gpu",
                "--disable-background-networking",
                "--disable-component-update",
                "--disable-sync",
                "--no-first-run",
                "--enable-unsafe-swiftshader",
                "--use-angle=swiftshader",
                f"--window-size={args.width},{args.height}",
                f"--user-data-dir={profile}",
                f"--remote-debugging-port={devtools_port}",
                "about:blank",
            ],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        targets = json.loads(wait_http(f"http://127.0.0.1:{devtools_port}/json", 30))
        page = next(t for t in targets if t.get("type") == "page")
        ws = websocket.create_connection(page["webSocketDebuggerUrl"], timeout=120)
        counter = [0]

        def call(method, **params):
            counter[0] += 1
            ws.send(json.dumps({"id": counter[0], "method": method, "params": params}))
            while True:
                msg = json.loads(ws.recv())
                if msg.get("id") == counter[0]:
                    if "error" in msg:
                        sys.exit(f"{method}: {msg['error']}")
                    return msg.get("result", {})

        call("Page.enable")
        call("Page.navigate", url=page_url)
        # The viewer is WebAssembly: it compiles, connects, loads the recording, draws.
        time.sleep(args.wait_s)
        for xy in args.click:
            x, y = (float(v) for v in xy.split(","))
            for kind in ("mousePressed", "mouseReleased"):
                call("Input.dispatchMouseEvent", type=kind, x=x, y=y, button="left", clickCount=1)
            time.sleep(5)
        shot = call("Page.captureScreenshot", format="png")
        with open(args.png, "wb") as f:
            f.write(base64.b64decode(shot["data"]))
        print(f"wrote {args.png}")
    finally:
        if browser is not None:
            browser.terminate()
            browser.wait(10)
        server.terminate()
        server.wait(10)


if __name__ == "__main__":
    main()
