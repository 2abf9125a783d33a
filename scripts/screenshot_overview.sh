#!/usr/bin/env bash
# The screenshot of a 500-channel monitoring site's Rerun overview,
# docs/img/rerun-overview-500.png (docs/rerun-monitoring.md, "The screenshot").
#
# Needs Debian's chromium and websocket-client besides the test requirements:
#   apt-get install -y chromium
#   pip install -r scripts/requirements.txt websocket-client==1.8.0
#
# Usage: scripts/screenshot_overview.sh [OUT.png] [WORK_DIR]
#   INCLINO=path/to/inclino (default: `inclino` on the PATH, else target/release or
#   target/debug under $CARGO_TARGET_DIR or ./target); WAIT_S: seconds the software-rendered
#   web viewer gets to load the recording (default 300).
set -euo pipefail

repo="$(cd "$(dirname "$0")/.." && pwd)"
out="$(realpath -m "${1:-$repo/docs/img/rerun-overview-500.png}")"
work="$(realpath -m "${2:-$(mktemp -d /tmp/inclino-overview.XXXXXX)}")"
wait_s="${WAIT_S:-300}"

if [[ -z "${INCLINO:-}" ]]; then
    if command -v inclino >/dev/null; then
        INCLINO=inclino
    else
        target="${CARGO_TARGET_DIR:-$repo/target}"
        for p in "$target/release/inclino" "$target/debug/inclino"; do
            if [[ -x "$p" ]]; then INCLINO="$p"; break; fi
        done
    fi
fi
[[ -n "${INCLINO:-}" ]] || { echo "no inclino binary: cargo build, or set INCLINO" >&2; exit 1; }

# The site: 500 channels, a day of scans every 2 minutes, a settlement trough from hour 8
# to hour 22 (speed 1000: the day in about 90 s).
python3 "$repo/scripts/monitoring_site.py" "$work" --speed 1000
cd "$work"
# The baseline over the first 6 hours (2026-12-01 00:00 to 06:00 UTC), before the trough.
"$INCLINO" baseline --config site.toml --input raw.csv --start 1796083200 --duration 21600 \
    --output baseline.toml >baseline.log
rm -f raft500.rrd
"$INCLINO" run --config site.toml --rrd raft500.rrd >run.log 2>&1
grep -E "alarm states now|raised or without data" run.log

# The web viewer; a 1143 px window gives a 1800 x 1000 capture (headless Chromium's own
# bar takes the rest).
mkdir -p "$(dirname "$out")"
python3 "$repo/scripts/screenshot.py" raft500.rrd "$work/overview.png" --wait-s "$wait_s" \
    --width 1800 --height 1143
# A palette PNG keeps the file small (the viewer's flat colours lose nothing visible).
if command -v convert >/dev/null && convert -version 2>/dev/null | grep -q ImageMagick; then
    convert "$work/overview.png" -colors 256 PNG8:"$out"
else
    cp "$work/overview.png" "$out"
fi
ls -l "$out"
