#!/usr/bin/env python3
"""Scenario benchmark: the paper's comparison (Tang, Ren et al., IROS 2023,
Tables I/II and the exploration-efficiency figures), measured here.

Runs bubble_sim over scenes x sensors x planners x seeds, in parallel, then
aggregates the run folders into Markdown tables and explored-volume plots.

  benchmarks/scenarios                 # full suite: Building/AVIA, Forest/AVIA, Forest/MID360 x bubble,fuel,greedy x 4 seeds
  benchmarks/scenarios --quick         # one seed, pillars scene (AVIA, MID360), 300 s: a few minutes
  benchmarks/scenarios --planners bubble,greedy   # leave fuel out (~2 h of wall time per 1,200 s big-scene run)
  benchmarks/scenarios --aggregate-only --out results/scenarios   # re-aggregate existing runs

Besides Tables I/II and the efficiency table, the report compares bubble with
fuel and greedy at equal coverage (time and distance to reach 25/50/75/90/98 %),
which also ranks runs that were stopped before they finished.

Finished runs (a summary.json in their folder) are not run again, so an
interrupted suite resumes. Results: OUT/report.md, OUT/volume_<scene>_<sensor>.png;
with --update-docs the report replaces the block between the scenario markers
in docs/benchmarks.md and the plots are copied into docs/img/.
"""
import argparse
import concurrent.futures as cf
import json
import math
import os
import shutil
import statistics
import subprocess
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
FULL = [("building", "avia"), ("forest", "avia"), ("forest", "mid360")]
QUICK = [("pillars", "avia"), ("pillars", "mid360")]
PLANNERS = ["bubble", "fuel", "greedy"]
# Ratios reported in the paper (bubble vs FUEL), for the side-by-side table.
PAPER = {
    ("building", "avia"): {"planner_time": 2.7, "distance": 0.25, "completion": None},
    ("forest", "avia"): {"planner_time": 4.0, "distance": 0.27, "completion": 0.49},
    ("forest", "mid360"): {"planner_time": 4.7, "distance": None, "completion": None},
}
MARK_BEGIN = "<!-- scenarios:begin -->"
MARK_END = "<!-- scenarios:end -->"


def run_one(exe, scene, sensor, planner, seed, out, time_limit, v_max, no_return_range):
    folder = os.path.join(out, f"{scene}_{sensor}_{planner}_s{seed}")
    if os.path.exists(os.path.join(folder, "summary.json")):
        return folder, "cached", 0.0
    os.makedirs(folder, exist_ok=True)
    cmd = [exe, "--scene", scene, "--sensor", sensor, "--planner", planner, "--seed", str(seed),
           "--out", folder, "--time-limit", str(time_limit), "--v-max", str(v_max)]
    if no_return_range > 0:
        cmd += ["--no-return-range", str(no_return_range)]
    t0 = time.time()
    with open(os.path.join(folder, "log.txt"), "w") as log:
        rc = subprocess.call(cmd, stdout=log, stderr=subprocess.STDOUT)
    return folder, f"rc={rc}", time.time() - t0


def load(folder):
    p = os.path.join(folder, "summary.json")
    if not os.path.exists(p):
        return None
    with open(p) as f:
        s = json.load(f)
    s["_folder"] = folder
    tl = []
    tp = os.path.join(folder, "timeline.csv")
    if os.path.exists(tp):
        with open(tp) as f:
            header = f.readline().strip().split(",")
            for line in f:
                vals = line.strip().split(",")
                if len(vals) == len(header):
                    tl.append(dict(zip(header, map(float, vals))))
    s["_timeline"] = tl
    return s


def coverage_at(r, t):
    """Coverage of run r at simulated time t (last timeline sample at or before t)."""
    c = 0.0
    for row in r["_timeline"]:
        if row["t_s"] <= t + 1e-9:
            c = row["coverage"]
    return c


def reach(r, level):
    """(time, distance) at which run r first reached coverage `level`, or None."""
    for row in r["_timeline"]:
        if row["coverage"] >= level - 1e-12:
            return row["t_s"], row["distance_m"]
    return None


# Completion (#10): coverage >= 98 % of the explorable volume.
DONE = 0.98
# Coverage levels of the equal-coverage comparison (the last is completion).
LEVELS = [0.25, 0.5, 0.75, 0.9, DONE]


def mean(xs):
    xs = [x for x in xs if x is not None and not (isinstance(x, float) and math.isnan(x))]
    return statistics.fmean(xs) if xs else float("nan")


def fmt(x, nd=3):
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "–"
    return f"{x:.{nd}f}"


def mmr(xs, nd=1):
    xs = [x for x in xs if x is not None]
    if not xs:
        return "–"
    return f"{statistics.fmean(xs):.{nd}f} ({min(xs):.{nd}f}–{max(xs):.{nd}f})"


def stage(s, name):
    return s.get("stage_time_mean_s", {}).get(name)


def plot(groups, scene, sensor, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(7, 4))
    for planner, runs in groups.items():
        runs = [r for r in runs if r["_timeline"]]
        if not runs:
            continue
        t_end = max(r["_timeline"][-1]["t_s"] for r in runs)
        grid = [t_end * i / 200.0 for i in range(201)]
        curves = []
        for r in runs:
            tl = r["_timeline"]
            vals, j = [], 0
            for t in grid:
                while j + 1 < len(tl) and tl[j + 1]["t_s"] <= t:
                    j += 1
                vals.append(tl[j]["explored_volume_m3"] if tl[j]["t_s"] <= t else 0.0)
            curves.append(vals)
        m = [statistics.fmean(c[i] for c in curves) for i in range(len(grid))]
        lo = [min(c[i] for c in curves) for i in range(len(grid))]
        hi = [max(c[i] for c in curves) for i in range(len(grid))]
        line, = ax.plot(grid, m, label=f"{planner} (n={len(runs)})")
        ax.fill_between(grid, lo, hi, color=line.get_color(), alpha=0.2)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("explored volume [m³]")
    ax.set_title(f"{scene} / {sensor}: explored volume (mean, min–max band)")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def planner_time(r):
    """Mean plan() time of a run [s]: thread CPU time when the run recorded it
    (a shared machine does not inflate it; plan() runs on one thread), else
    the wall clock."""
    return r.get("planner_cpu_time_mean_s", r["planner_time_mean_s"])


def seed_of(r):
    return int(os.path.basename(r["_folder"]).rsplit("_s", 1)[1])


def paired(g, other):
    """Bubble's and `other`'s runs of the seeds both have (the ratios compare like with like)."""
    b = {seed_of(r): r for r in g.get("bubble", [])}
    o = {seed_of(r): r for r in g.get(other, [])}
    common = sorted(set(b) & set(o))
    return [b[s] for s in common], [o[s] for s in common]


def aggregate(out, combos, seeds, cmdline):
    runs = {}
    for scene, sensor in combos:
        for planner in PLANNERS:
            for seed in seeds:
                s = load(os.path.join(out, f"{scene}_{sensor}_{planner}_s{seed}"))
                if s:
                    runs.setdefault((scene, sensor), {}).setdefault(planner, []).append(s)
    L = []
    L.append(f"Reproduce: `{cmdline}` (runs in `{os.path.relpath(out, ROOT)}/`). "
             f"Seeds {list(seeds)}; time limit and v_max as in each summary.json.")
    L.append("")
    L.append("### Table I — average planner run time per iteration [s]")
    L.append("")
    L.append("Thread CPU time of plan() where the run recorded it (wall clock otherwise); the "
             "per-stage times of Table II are wall clock.")
    L.append("")
    L.append("| scene / sensor | " + " | ".join(PLANNERS) + " | fuel ÷ bubble (seeds both ran) |")
    L.append("|---|" + "---|" * (len(PLANNERS) + 1))
    for key, g in runs.items():
        vals = {p: mean([planner_time(r) for r in g.get(p, [])]) for p in PLANNERS}
        pb, pf = paired(g, "fuel")
        tb = mean([planner_time(r) for r in pb])
        ratio = mean([planner_time(r) for r in pf]) / tb if pb and tb > 0 else float("nan")
        L.append(f"| {key[0]} / {key[1]} | " + " | ".join(fmt(vals[p], 4) for p in PLANNERS) +
                 f" | {fmt(ratio, 2)}× |")
    L.append("")
    L.append("### Table II — per-stage compute time, mean per plan() [ms]")
    L.append("")
    L.append("| scene / sensor | planner | frontier | viewpoints | front-end | cost matrix | TSP | back-end | trajectory | total |")
    L.append("|---|---|---|---|---|---|---|---|---|---|")
    for key, g in runs.items():
        for p in ("bubble", "fuel"):
            rs = g.get(p, [])
            if not rs:
                continue
            f_ = mean([stage(r, "frontier") for r in rs])
            v_ = mean([stage(r, "viewpoints") for r in rs])
            c_ = mean([stage(r, "cost_matrix") for r in rs])
            t_ = mean([stage(r, "tsp") for r in rs])
            tr = mean([stage(r, "trajectory") for r in rs])
            tot = mean([stage(r, "total") for r in rs])
            ms = lambda x: fmt(x * 1e3, 2)
            L.append(f"| {key[0]} / {key[1]} | {p} | {ms(f_)} | {ms(v_)} | {ms(f_ + v_)} | {ms(c_)} | "
                     f"{ms(t_)} | {ms(c_ + t_)} | {ms(tr)} | {ms(tot)} |")
    L.append("")
    L.append("### Exploration efficiency — mean (min–max) over seeds")
    L.append("")
    L.append("Runs end for different reasons (status column). Completion as #10 defines it is the first "
             f"time a run's coverage reached {100 * DONE:.0f} % of the explorable volume (the two "
             f"{100 * DONE:.0f} % columns, over the runs that reached it); the last column compares the "
             "planners at the same simulated time: the earliest end of any run of that scene.")
    L.append("")
    L.append(f"| scene / sensor | planner | runs | status | end [s] | distance [m] | coverage [%] | "
             f"{100 * DONE:.0f} % at [s] | distance to {100 * DONE:.0f} % [m] | coverage at common t [%] |")
    L.append("|---|---|---|---|---|---|---|---|---|---|")
    for key, g in runs.items():
        t_common = min(r["completion_time_s"] for p in PLANNERS for r in g.get(p, []))
        for p in PLANNERS:
            rs = g.get(p, [])
            if not rs:
                continue
            st = ", ".join(sorted(set(r.get("status", "?") for r in rs)))
            done = [d for d in (reach(r, DONE) for r in rs) if d]
            nd = f" ({len(done)} of {len(rs)})" if len(done) < len(rs) else ""
            L.append(f"| {key[0]} / {key[1]} | {p} | {len(rs)} | {st} | {mmr([r['completion_time_s'] for r in rs])} | "
                     f"{mmr([r['flight_distance_m'] for r in rs])} | {mmr([100 * r['coverage'] for r in rs], 2)} | "
                     f"{mmr([d[0] for d in done])}{nd} | {mmr([d[1] for d in done])}{nd} | "
                     f"{mmr([100 * coverage_at(r, t_common) for r in rs], 2)} (t = {t_common:.0f} s) |")
    L.append("")
    L.append("### Ours vs the paper (bubble relative to fuel)")
    L.append("")
    L.append(f"Over the seeds both planners ran. Distance and completion time are those to {100 * DONE:.0f} % "
             "coverage. A fuel run that ended below it (time limit, or stopped) contributes its time and "
             "distance at its end, less than it would need: the figure is then a lower bound (≥), and only "
             "if that run flew at least as long as bubble's took to complete. The targets of #10: bubble's "
             "distance ≤ 0.8× (20 % shorter) and completion time ≤ 0.7× (30 % less) fuel's.")
    L.append("")
    L.append("| scene / sensor | planner-time speed-up (ours / paper) | distance shorter (ours / paper) | completion time less (ours / paper) |")
    L.append("|---|---|---|---|")
    for key, g in runs.items():
        b, f = paired(g, "fuel")
        if not b:
            continue
        sp = mean([planner_time(r) for r in f]) / max(1e-12, mean([planner_time(r) for r in b]))
        pp = PAPER.get(key, {})
        pv = lambda k, pct: ("–" if pp.get(k) is None else (f"{100 * pp[k]:.0f}%" if pct else f"{pp[k]:.1f}×"))
        tb, db, tf, df = [], [], [], []
        bound, why = False, None
        for rb, rf in zip(b, f):
            cb, cf = reach(rb, DONE), reach(rf, DONE)
            if not cb:
                why = f"bubble seed {seed_of(rb)} did not reach {100 * DONE:.0f} %"
                break
            if not cf:
                if rf["completion_time_s"] < cb[0]:
                    why = (f"fuel seed {seed_of(rf)} ended at {rf['completion_time_s']:.0f} s, before bubble's "
                           f"{100 * DONE:.0f} % at {cb[0]:.0f} s")
                    break
                cf, bound = (rf["completion_time_s"], rf["flight_distance_m"]), True
            tb.append(cb[0]); db.append(cb[1]); tf.append(cf[0]); df.append(cf[1])
        if why:
            L.append(f"| {key[0]} / {key[1]} | {sp:.2f}× / {pv('planner_time', False)} | "
                     f"not comparable ({why}) / {pv('distance', True)} | not comparable / {pv('completion', True)} |")
            continue
        dd = 1 - mean(db) / max(1e-12, mean(df))
        ct = 1 - mean(tb) / max(1e-12, mean(tf))
        ge = "≥ " if bound else ""
        L.append(f"| {key[0]} / {key[1]} | {sp:.2f}× / {pv('planner_time', False)} | {ge}{100 * dd:.0f}% "
                 f"({mean(db):.0f} vs {ge}{mean(df):.0f} m) / {pv('distance', True)} | {ge}{100 * ct:.0f}% "
                 f"({mean(tb):.0f} vs {ge}{mean(tf):.0f} s) / {pv('completion', True)} |")
    L.append("")
    L.append("### Bubble vs the baselines at equal coverage")
    L.append("")
    L.append("Simulated time and flight distance bubble needs to reach a coverage level, divided by the "
             "baseline's, over the seeds where both runs reached it (mean, min–max over seeds; n seeds). "
             "It compares runs that did not finish, or were stopped early (status cancelled), up to the "
             "coverage they reached. Targets of #10 at completion: time ≤ 0.7×, distance ≤ 0.8× fuel's.")
    L.append("")
    L.append("| scene / sensor | baseline | coverage | seeds | time ÷ baseline | distance ÷ baseline |")
    L.append("|---|---|---|---|---|---|")
    for key, g in runs.items():
        b = {seed_of(r): r for r in g.get("bubble", [])}
        for base in ("fuel", "greedy"):
            o = {seed_of(r): r for r in g.get(base, [])}
            common = sorted(set(b) & set(o))
            for lv in LEVELS if common else []:
                tr, dr = [], []
                at_start = 0  # seeds where the baseline had the level from its first scan (no ratio)
                for sd in common:
                    rb, ro = reach(b[sd], lv), reach(o[sd], lv)
                    if rb and ro and ro[0] > 0 and ro[1] > 0:
                        tr.append(rb[0] / ro[0])
                        dr.append(rb[1] / ro[1])
                    elif rb and ro and ro[0] == 0:
                        at_start += 1
                if not tr and at_start:
                    L.append(f"| {key[0]} / {key[1]} | {base} | {100 * lv:.0f} % | {at_start} of {len(common)} "
                             f"at t = 0 (the first scans) | – | – |")
                    continue
                if not tr:
                    L.append(f"| {key[0]} / {key[1]} | {base} | {100 * lv:.0f} % | 0 of {len(common)} reached it | – | – |")
                    break
                L.append(f"| {key[0]} / {key[1]} | {base} | {100 * lv:.0f} % | {len(tr)} of {len(common)} | "
                         f"{mmr(tr, 2)} | {mmr(dr, 2)} |")
    L.append("")
    pngs = []
    for key, g in runs.items():
        png = os.path.join(out, f"volume_{key[0]}_{key[1]}.png")
        try:
            plot(g, key[0], key[1], png)
            pngs.append(png)
        except ImportError:
            L.append("(matplotlib missing: no plot)")
    return "\n".join(L), pngs


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--seeds", type=int, default=None)
    ap.add_argument("--planners", default=",".join(PLANNERS),
                    help="comma-separated subset of " + ",".join(PLANNERS) + " to run (aggregation reads every "
                         "planner's finished runs); e.g. bubble,greedy to leave out fuel, ~2 h of wall time per "
                         "1,200 s run on the big scenes")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--time-limit", type=float, default=None,
                    help="simulated seconds per run (default 1200; --quick: 300, which the Pillars bubble run "
                         "needs less than half of)")
    ap.add_argument("--v-max", type=float, default=2.5)
    ap.add_argument("--no-return-range", type=float, default=0.0,
                    help="bubble_sim --no-return-range: LiDAR rays without a hit return a marker at this range "
                         "(> 30 m), so the planners' maps learn the empty sky; 0 = hits only")
    ap.add_argument("--build-dir", default=os.path.join(ROOT, "build"))
    ap.add_argument("--out", default=None)
    ap.add_argument("--aggregate-only", action="store_true")
    ap.add_argument("--update-docs", action="store_true")
    a = ap.parse_args()
    planners = [p.strip() for p in a.planners.split(",") if p.strip()]
    bad = [p for p in planners if p not in PLANNERS]
    if bad or not planners:
        sys.exit(f"scenarios: --planners: unknown planner(s) {bad} (choose from {PLANNERS})")
    if a.time_limit is None:
        a.time_limit = 300.0 if a.quick else 1200.0
    combos = QUICK if a.quick else FULL
    nseeds = a.seeds if a.seeds else (1 if a.quick else 4)
    seeds = list(range(1, nseeds + 1))
    out = os.path.abspath(a.out or os.path.join(ROOT, "results", "scenarios_quick" if a.quick else "scenarios"))
    os.makedirs(out, exist_ok=True)
    exe = os.path.join(a.build_dir, "examples", "bubble_sim")
    if not a.aggregate_only:
        if not os.access(exe, os.X_OK):
            sys.exit(f"scenarios: {exe} not found; build first (cmake --build build -j2)")
        jobs = [(exe, sc, se, p, s, out, a.time_limit, a.v_max, a.no_return_range)
                for sc, se in combos for s in seeds for p in planners]
        t0 = time.time()
        with cf.ThreadPoolExecutor(max_workers=a.jobs) as ex:
            for folder, st, dt in ex.map(lambda j: run_one(*j), jobs):
                print(f"[{time.time() - t0:7.1f}s] {os.path.basename(folder)}: {st} ({dt:.1f}s)", flush=True)
    cmdline = ("benchmarks/scenarios" + (" --quick" if a.quick else "") + (f" --seeds {a.seeds}" if a.seeds else "")
               + (f" --time-limit {a.time_limit:g}" if a.time_limit != (300.0 if a.quick else 1200.0) else "")
               + (f" --v-max {a.v_max:g}" if a.v_max != 2.5 else "")
               + (f" --no-return-range {a.no_return_range:g}" if a.no_return_range > 0 else ""))
    report, pngs = aggregate(out, combos, seeds, cmdline)
    with open(os.path.join(out, "report.md"), "w") as f:
        f.write(report + "\n")
    print(report)
    if a.update_docs:
        img = os.path.join(ROOT, "docs", "img")
        os.makedirs(img, exist_ok=True)
        links = []
        for p in pngs:
            shutil.copy(p, os.path.join(img, os.path.basename(p)))
            links.append(f"![{os.path.basename(p)}](img/{os.path.basename(p)})")
        doc = os.path.join(ROOT, "docs", "benchmarks.md")
        text = open(doc).read()
        # The quick variant has its own block, so it never replaces the full tables.
        begin, end = (MARK_BEGIN.replace("scenarios", "scenarios-quick"), MARK_END.replace("scenarios", "scenarios-quick")) \
            if a.quick else (MARK_BEGIN, MARK_END)
        block = begin + "\n" + report + "\n" + "\n".join(links) + "\n" + end
        if begin in text and end in text:
            text = text[: text.index(begin)] + block + text[text.index(end) + len(end):]
        else:
            text += "\n" + block + "\n"
        open(doc, "w").write(text)
        print(f"updated {doc}")


if __name__ == "__main__":
    main()
