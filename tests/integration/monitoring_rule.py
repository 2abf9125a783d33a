"""A second implementation of the movement stage's alarm rule (docs/monitoring.md,
"Alarm levels"), written from the documentation, for tests/integration/monitoring.rs.

Reads a results CSV with the movement columns and the site's one `tilt` rule, and prints
the level changes the rule predicts, one line each: t_s,channel,kind,to,from.

Usage: monitoring_rule.py RESULTS.csv SMOOTHING_SAMPLES ALERT ALARM ACTION PERSISTENCE_S HYSTERESIS
"""

import csv
import math
import sys

EXCLUDED = {"invalid_input", "saturated", "stuck", "spike", "time_backwards", "gravity", "anomaly"}


def main():
    path = sys.argv[1]
    k = int(sys.argv[2])
    thresholds = [float(x) for x in sys.argv[3:6]]
    persistence = float(sys.argv[6])
    hysteresis = float(sys.argv[7])
    windows = {}
    state = {}
    out = []
    with open(path) as f:
        for row in csv.DictReader(f):
            ch = int(row["channel"])
            t = float(row["t_s"])
            d1, d2 = row["tilt1_change_deg"], row["tilt2_change_deg"]
            words = set(filter(None, row["flags"].split("|")))
            if not d1 or not d2 or words & EXCLUDED:
                continue
            w = windows.setdefault(ch, ([], []))
            w[0].append(float(d1))
            w[1].append(float(d2))
            if len(w[0]) > k:
                del w[0][0]
                del w[1][0]
            if len(w[0]) < k:
                continue
            m1 = sorted(w[0])[(k - 1) // 2]
            m2 = sorted(w[1])[(k - 1) // 2]
            value = 1000.0 * math.tan(math.radians(math.hypot(m1, m2)))
            s = state.setdefault(ch, {"level": 0, "taken": [False] * 3,
                                      "beyond": [None] * 3, "below": [None] * 3})
            for i, thr in enumerate(thresholds):
                if value >= thr:
                    if s["beyond"][i] is None:
                        s["beyond"][i] = t
                else:
                    s["beyond"][i] = None
                if value < (1.0 - hysteresis) * thr:
                    if s["below"][i] is None:
                        s["below"][i] = t
                else:
                    s["below"][i] = None
                if not s["taken"][i] and s["beyond"][i] is not None and t - s["beyond"][i] >= persistence:
                    s["taken"][i] = True
                elif s["taken"][i] and s["below"][i] is not None and t - s["below"][i] >= persistence:
                    s["taken"][i] = False
            level = max([i + 1 for i in range(3) if s["taken"][i]], default=0)
            if level != s["level"]:
                kind = ("alarm_raised" if s["level"] == 0 else
                        "alarm_cleared" if level == 0 else "alarm_level_changed")
                out.append("%r,%d,%s,%d,%d" % (t, ch, kind, level, s["level"]))
                s["level"] = level
    print("\n".join(out))


if __name__ == "__main__":
    main()
