#!/usr/bin/env python3
"""Markdown tables for docs/RESULTS.md from an experiment's committed CSVs.

    python3 docs/results/tables.py summary DIR [COLUMNS...]   # one row per condition
    python3 docs/results/tables.py tests DIR [METRIC]          # tests against the reference
    python3 docs/results/tables.py stuck DIR                   # stuck counts: schedule x algorithm
    python3 docs/results/tables.py pooled gaps igaps DIR...     # stuck counts summed over DIRs
    python3 docs/results/tables.py bysize DIR                  # fig2b, large: sizes side by side

DIR is a directory with summary.csv / tests.csv (docs/results/NAME or runs/experiments/NAME).
Only reads and formats: every number printed is in the CSV.
"""
import csv
import sys
from collections import OrderedDict


def rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def pm(r, m, s, d=2):
    return f"{float(r[m]):.{d}f} ± {float(r[s]):.{d}f}"


def ci(r, lo, hi, d=2):
    if not r[lo]:
        return ""
    return f"[{float(r[lo]):.{d}f}, {float(r[hi]):.{d}f}]"


def summary(d):
    print("| condition | group | final reward (95 % CI) | mean over the run (95 % CI) | reached the level | KM median time to level | stuck (arm/jam) |")
    print("|---|---|---|---|---|---|---|")
    for r in rows(f"{d}/summary.csv"):
        med = r["level_km_median"] or "not reached"
        print(
            f"| {r['label']} | {r['group']} | {float(r['final_mean']):.2f} {ci(r, 'final_ci_lo', 'final_ci_hi')} "
            f"| {float(r['auc_mean']):.2f} {ci(r, 'auc_ci_lo', 'auc_ci_hi')} "
            f"| {r['level_reached']}/{r['runs']} | {med} | {r['stuck']}/{r['runs']} ({r['arm']}/{r['jam']}) |"
        )


def tests(d, metric=None):
    print("| group | metric | test | a | b | value a | value b | p | Holm p (family size) |")
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows(f"{d}/tests.csv"):
        if metric and r["metric"] != metric:
            continue
        print(
            f"| {r['group']} | {r['metric']} | {r['test']} | {r['a']} | {r['b']} | {r['value_a']} | {r['value_b']} "
            f"| {float(r['p']):.2g} | {float(r['holm_p']):.2g} ({r['family_size']}) |"
        )


def stuck(d):
    table = OrderedDict()
    labels = []
    for r in rows(f"{d}/summary.csv"):
        table.setdefault(r["group"], {})[r["label"]] = r
        if r["label"] not in labels:
            labels.append(r["label"])
    print("| robot, schedule | " + " | ".join(f"{l}: stuck / final" for l in labels) + " |")
    print("|---|" + "---|" * len(labels))
    for g, by in table.items():
        cells = []
        for l in labels:
            r = by.get(l)
            cells.append(f"{r['stuck']}/{r['runs']} / {float(r['final_mean']):.1f}" if r else "")
        print(f"| {g} | " + " | ".join(cells) + " |")



def bysize(d):
    """fig2b / large: per robot size, GAPS, IGAPS, LLGAPS side by side, then the tests."""
    by = {}
    for r in rows(f"{d}/summary.csv"):
        by.setdefault(int(r["modules"]), {})[r["condition"].split("-")[0]] = r
    algs = ["gaps", "igaps", "llgaps"]
    print("| modules | " + " | ".join(f"{a.upper()}: median time to level (reached)" for a in algs)
          + " | " + " | ".join(f"{a.upper()} final" for a in algs) + " | stuck G / I / L |")
    print("|---|" + "---|" * 7)
    for n in sorted(by):
        x = by[n]
        med = lambda r: f"{r['level_km_median'] or 'not reached'} ({r['level_reached']}/{r['runs']})"
        fin = lambda r: f"{float(r['final_mean']):.1f} ± {float(r['final_se']):.1f}"
        print(f"| {n} | " + " | ".join(med(x[a]) for a in algs) + " | " + " | ".join(fin(x[a]) for a in algs)
              + " | " + " / ".join(x[a]["stuck"] for a in algs) + " |")
    t = rows(f"{d}/tests.csv")
    print()
    print("| modules | IGAPS vs GAPS: time to level (log-rank p, Holm) | final (Welch p, Holm) | LLGAPS vs GAPS: time to level | final |")
    print("|---|---|---|---|---|")
    for n in sorted(by):
        def get(b, metric, test):
            for r in t:
                if (r["a"] == f"gaps-{n}" and r["b"] == f"{b}-{n}" and r["metric"] == metric
                        and r["test"].startswith(test)):
                    return f"{float(r['p']):.2g}, {float(r['holm_p']):.2g}"
            return ""
        print(f"| {n} | {get('igaps', 'time_to_level', 'log-rank')} | {get('igaps', 'final_reward', 'welch')} "
              f"| {get('llgaps', 'time_to_level', 'log-rank')} | {get('llgaps', 'final_reward', 'welch')} |")


def fisher(a, na, b, nb):
    """Two-sided Fisher exact test (as experiments/src/experiment/resample.rs)."""
    from math import comb
    k, n = a + b, na + nb
    p = lambda x: comb(k, x) * comb(n - k, na - x) / comb(n, na)
    seen = p(a)
    return min(1.0, sum(p(x) for x in range(max(0, k - nb), min(k, na) + 1) if p(x) <= seen * (1 + 1e-7)))


def pooled(cond_a, cond_b, dirs):
    """Stuck counts of two conditions (by key prefix) summed over experiment directories."""
    tot = {cond_a: [0, 0], cond_b: [0, 0]}
    for d in dirs:
        for r in rows(f"{d}/summary.csv"):
            for c in tot:
                if r["condition"].split("-")[0] == c:
                    tot[c][0] += int(r["stuck"])
                    tot[c][1] += int(r["runs"])
    (a, na), (b, nb) = tot[cond_a], tot[cond_b]
    print(f"{cond_a}: {a}/{na} stuck; {cond_b}: {b}/{nb} stuck; Fisher exact p = {fisher(a, na, b, nb):.3g}")


if __name__ == "__main__" and sys.argv[1] == "pooled":
    pooled(sys.argv[2], sys.argv[3], sys.argv[4:])


if __name__ == "__main__" and sys.argv[1] != "pooled":
    what, d = sys.argv[1], sys.argv[2]
    {"summary": lambda: summary(d), "tests": lambda: tests(d, *sys.argv[3:4]), "stuck": lambda: stuck(d), "bysize": lambda: bysize(d)}[what]()
