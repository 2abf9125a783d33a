#!/usr/bin/env bash
# The screenshot of `inclino report`, docs/img/report.png (docs/results-archive.md,
# "Reports"): the synthetic structure of the monitoring tests (four channels, four days at
# 0.1 Hz, tests/integration/monitoring_structure.py) with positions on a 12 m x 20 m
# foundation, its baseline with the thermal fit, imported and reprocessed into a results
# archive, one acknowledgement in a journal, reported hourly and captured in headless
# Chromium.
#
# Needs Debian's chromium (`apt-get install -y chromium`) besides the test requirements.
#
# Usage: scripts/screenshot_report.sh [OUT.png] [WORK_DIR]
#   INCLINO=path/to/inclino (default: `inclino` on the PATH, else target/release or
#   target/debug under $CARGO_TARGET_DIR or ./target).
set -euo pipefail

repo="$(cd "$(dirname "$0")/.." && pwd)"
out="$(realpath -m "${1:-$repo/docs/img/report.png}")"
work="$(realpath -m "${2:-$(mktemp -d /tmp/inclino-report.XXXXXX)}")"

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
browser="$(command -v chromium || command -v chromium-browser || command -v google-chrome || true)"
[[ -n "$browser" ]] || { echo "no chromium: apt-get install -y chromium" >&2; exit 1; }

mkdir -p "$work"
cp -r "$repo/tests/data/monitoring/sensors" "$work/"
python3 - "$repo/tests/data/monitoring/site.toml" "$work/site.toml" <<'PY'
import sys
text = open(sys.argv[1]).read()
positions = {1: "[0.0, 0.0, 0.0]", 2: "[0.0, 12.0, 0.0]", 3: "[-20.0, 0.0, 0.0]", 4: "[-20.0, 12.0, 0.0]"}
for i, p in positions.items():
    key = f'id = {i}\nsensor = "sensors/MON-{i}.toml"\n'
    assert key in text, key
    text = text.replace(key, f"{key}position_m = {p}\n")
open(sys.argv[2], "w").write(text)
PY
cd "$work"
python3 "$repo/tests/integration/monitoring_structure.py" raw.csv
"$INCLINO" baseline --config site.toml --input raw.csv --start 0 --duration 21600 \
    --thermal-start 0 --thermal-duration 86400 --output baseline.toml >baseline.log
rm -rf raw results
"$INCLINO" import --input raw.csv --output raw >import.log
"$INCLINO" reprocess --config site.toml --archive raw --output results --quiet >reprocess.log
# Channel 2's alarm acknowledged (the notifier's journal, docs/notifications.md).
cat >acks.jsonl <<'JSON'
{"number":1,"site":"monitoring-test","channel":2,"level":"alarm","by":"A. Engineer","note":"step seen on site, crack gauge fitted","at":"1970-01-02T12:30:00Z","at_unix_s":131400.0}
JSON
"$INCLINO" report --archive results --config site.toml --every 1h --acks acks.jsonl \
    --output report.html --pdf report.pdf
"$browser" --headless --no-sandbox --disable-gpu --hide-scrollbars --window-size=1000,1900 \
    --user-data-dir="$work/chromium" --screenshot="$out" "file://$work/report.html" 2>/dev/null
echo "$out: $(stat -c %s "$out") bytes; the report: $work/report.html, $work/report.pdf"
