#!/usr/bin/env python3
"""benchmarks/scenarios.py's report on made-up runs (issue #10): completion is
the first time at 98 % coverage; the paper comparison uses it, gives a lower
bound (>=) when the fuel run ended below 98 % after bubble completed, and says
why it cannot compare otherwise. Standard library only (the plots are skipped
without matplotlib)."""
import importlib.util
import json
import os
import sys
import tempfile

HERE = os.path.dirname(os.path.abspath(__file__))
SPEC = importlib.util.spec_from_file_location(
    "scenarios", os.path.join(HERE, "..", "..", "benchmarks", "scenarios.py"))
sc = importlib.util.module_from_spec(SPEC)
SPEC.loader.exec_module(sc)

failures = []


def check(cond, what):
    if not cond:
        failures.append(what)


def make_run(out, planner, end_t, end_cov, t98, speed, status, cpu, c0=0.0):
    """A run whose coverage rises linearly from c0 to 0.98 at t98 (or to
    end_cov at end_t if t98 is None) and flies at `speed` m/s."""
    d = os.path.join(out, f"forest_avia_{planner}_s1")
    os.makedirs(d)
    rows = []
    t = 0.0
    while t <= end_t + 1e-9:
        if t98 is not None:
            c = c0 + (0.98 - c0) * t / t98 if t <= t98 else 0.98 + (end_cov - 0.98) * (t - t98) / max(end_t - t98, 1e-9)
        else:
            c = c0 + (end_cov - c0) * t / end_t
        rows.append((t, 1000.0 * c, c, speed * t, cpu))
        t += 1.0
    with open(os.path.join(d, "timeline.csv"), "w") as f:
        f.write("t_s,explored_volume_m3,coverage,distance_m,planner_time_s\n")
        for r in rows:
            f.write(",".join(repr(x) for x in r) + "\n")
    summary = {"scene": "forest", "sensor": "avia", "planner": planner, "seed": 1, "status": status,
               "finished": status == "finished", "completion_time_s": end_t, "flight_distance_m": speed * end_t,
               "coverage": end_cov, "planner_time_mean_s": cpu, "planner_cpu_time_mean_s": cpu,
               "stage_time_mean_s": {"frontier": 0.001, "viewpoints": 0.002, "cost_matrix": 0.003, "tsp": 0.004,
                                     "trajectory": 0.005, "total": 0.015}}
    with open(os.path.join(d, "summary.json"), "w") as f:
        json.dump(summary, f)


def paper_row(report):
    lines = [l for l in report.splitlines() if l.startswith("| forest / avia |") and "/ 4.0×" in l]
    check(len(lines) == 1, f"one paper-comparison row, got {len(lines)}")
    return lines[0] if lines else ""


def report_for(bubble, fuel, c0=0.0):
    with tempfile.TemporaryDirectory() as out:
        make_run(out, "bubble", *bubble, c0=c0)
        make_run(out, "fuel", *fuel, c0=c0)
        rep, _ = sc.aggregate(out, [("forest", "avia")], [1], "test")
        return rep


# Both complete: bubble 98 % at 500 s after 500 m, fuel at 800 s after 1,200 m.
rep = report_for((1000.0, 0.99, 500.0, 1.0, "finished", 0.05), (1000.0, 0.99, 800.0, 1.5, "finished", 0.5))
row = paper_row(rep)
check("10.00×" in row, "planner-time ratio 10.00x: " + row)
check("58% (500 vs 1200 m)" in row, "distance 1 - 500/1200 = 58 %: " + row)
check("38% (500 vs 800 s)" in row, "completion 1 - 500/800 = 38 %: " + row)
check("≥" not in row, "exact figures carry no bound: " + row)
eff = [l for l in rep.splitlines() if l.startswith("| forest / avia | bubble | 1 |")]
check(len(eff) == 1 and "| 500.0 (500.0–500.0) | 500.0 (500.0–500.0) |" in eff[0],
      "efficiency row: 98 % at 500 s after 500 m: " + (eff[0] if eff else "none"))

# Fuel reached 90 % by its 1,200 s limit, after bubble completed: lower bounds.
rep = report_for((1000.0, 0.99, 500.0, 1.0, "finished", 0.05), (1200.0, 0.90, None, 1.25, "time_limit", 0.5))
row = paper_row(rep)
check("≥ 67% (500 vs ≥ 1500 m)" in row, "distance bound 1 - 500/1500: " + row)
check("≥ 58% (500 vs ≥ 1200 s)" in row, "completion bound 1 - 500/1200: " + row)
eff = [l for l in rep.splitlines() if l.startswith("| forest / avia | fuel | 1 |")]
check(len(eff) == 1 and "– (0 of 1)" in eff[0], "fuel's 98 % columns empty: " + (eff[0] if eff else "none"))

# Fuel stopped at 400 s, before bubble's 98 % at 500 s: no bound.
rep = report_for((1000.0, 0.99, 500.0, 1.0, "finished", 0.05), (400.0, 0.70, None, 1.25, "cancelled", 0.5))
row = paper_row(rep)
check("not comparable (fuel seed 1 ended at 400 s, before bubble's 98 % at 500 s)" in row, row)

# Bubble never reached 98 %.
rep = report_for((1200.0, 0.64, None, 0.8, "time_limit", 0.1), (1200.0, 0.60, None, 0.8, "time_limit", 0.5))
row = paper_row(rep)
check("not comparable (bubble seed 1 did not reach 98 %)" in row, row)

# Both start above 25 % (the first scans of a small scene, as Pillars/MID360):
# the 25 % row says so, and the higher levels are still compared (the report
# of session 14 stopped at the 25 % row, "0 of 1 reached it").
rep = report_for((1000.0, 0.99, 500.0, 1.0, "finished", 0.05), (1000.0, 0.99, 800.0, 1.5, "finished", 0.5), c0=0.3)
eq = [l for l in rep.splitlines() if l.startswith("| forest / avia | fuel |")]
check(any("| 25 % | 1 of 1 at t = 0 (the first scans) |" in l for l in eq), "25 % at t = 0: " + "\n".join(eq))
r98 = [l for l in eq if "| 98 % | 1 of 1 |" in l]
check(len(r98) == 1 and "0.62 (0.62–0.62) | 0.42 (0.42–0.42)" in r98[0],
      "98 %: time 500/800, distance 500/1200: " + "\n".join(eq))

if failures:
    for f in failures:
        print("FAIL:", f)
    sys.exit(1)
print("scenarios report: all checks passed")
