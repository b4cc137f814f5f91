"""PPO (examples/ppo_sb3.py) against GAPS: a summary by blocks of episodes and a plot.

    python python/examples/plot_ppo.py --ppo python/results/ppo6/ppo-seed*.csv \\
        --gaps runs/gaps6/seed*/curve.csv --out python/results/ppo6

writes ``summary.txt`` and ``ppo-vs-gaps.png`` (needs matplotlib) in ``--out``. GAPS
curves come as ``coordinator train``'s ``curve.csv`` files (``--gaps``, the seed in the
path), or as ``compare_engine.py``'s tables, one column per seed, each reward times the
modules (``--wide gaps-engine=python/results/gaps6/engine.csv``,
``--wide gaps-parallel=python/results/gaps6/python-parallel.csv``: numpy GAPS over
``srmr.parallel_env``, the environment PPO trains on).
"""

import argparse
import csv
import os
import re

import numpy as np


def read_ppo(path):
    with open(path) as f:
        rows = [line for line in f if not line.startswith("#")]
    return [float(r["reward"]) for r in csv.DictReader(rows)]


def read_gaps(path):
    with open(path) as f:
        return [float(r["reward"]) for r in csv.DictReader(f)]


def read_wide(path, modules):
    with open(path) as f:
        rows = list(csv.DictReader(f))
    seeds = [k for k in rows[0] if k.startswith("seed")]
    return {int(k[4:]): [int(r[k]) / modules for r in rows] for k in seeds}


def seed_of(path):
    m = re.search(r"seed[^0-9]*([0-9]+)", path)
    if not m:
        raise SystemExit(f"{path}: no seed in its name (ppo-seed1.csv, seed1/curve.csv)")
    return int(m.group(1))


def main(argv=None):
    p = argparse.ArgumentParser()
    p.add_argument("--ppo", nargs="+", required=True)
    p.add_argument("--gaps", nargs="*", default=[])
    p.add_argument("--wide", action="append", default=[], metavar="WAY=FILE")
    p.add_argument("--modules", type=int, default=6)
    p.add_argument("--block", type=int, default=500)
    p.add_argument("--out", required=True)
    a = p.parse_args(argv)
    ways = {"ppo": {seed_of(f): read_ppo(f) for f in a.ppo}}
    if a.gaps:
        ways["gaps-engine"] = {seed_of(f): read_gaps(f) for f in a.gaps}
    for w in a.wide:
        name, _, path = w.partition("=")
        ways[name] = read_wide(path, a.modules)
    os.makedirs(a.out, exist_ok=True)
    episodes = min(len(c) for by in ways.values() for c in by.values())
    edges = list(range(0, episodes, a.block))
    lines = []
    seeds = {w: sorted(by) for w, by in ways.items()}
    lines.append(
        f"6 modules, T = 50; mean reward (cells East per episode) per block of {a.block} "
        f"episodes, mean over seeds +- standard error across seeds; seeds: "
        + "; ".join(f"{w} {','.join(map(str, s))}" for w, s in seeds.items())
    )
    head = f"{'way':>14}" + "".join(f"{f'{e}-{e + a.block - 1}':>16}" for e in edges)
    lines.append(head)
    for way, by in ways.items():
        m = np.array([[np.mean(by[s][e : e + a.block]) for e in edges] for s in sorted(by)])
        se = m.std(axis=0, ddof=1) / np.sqrt(len(m)) if len(m) > 1 else np.zeros(len(edges))
        lines.append(
            f"{way:>14}" + "".join(f"{mu:>9.2f} +-{s:<4.2f}" for mu, s in zip(m.mean(0), se))
        )
    text = "\n".join(lines) + "\n"
    with open(os.path.join(a.out, "summary.txt"), "w") as f:
        f.write(text)
    print(text, end="")
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print("matplotlib not installed: no plot")
        return
    fig, ax = plt.subplots(figsize=(7, 4), dpi=120)
    win = 100
    for way, colour in [
        ("gaps-engine", "tab:blue"),
        ("gaps-parallel", "tab:green"),
        ("ppo", "tab:orange"),
    ]:
        if way not in ways:
            continue
        by = ways[way]
        curves = np.array([by[s][:episodes] for s in sorted(by)])
        kernel = np.ones(win) / win
        smooth = np.array([np.convolve(c, kernel, mode="valid") for c in curves])
        x = np.arange(win - 1, episodes)
        mu = smooth.mean(0)
        se = smooth.std(0, ddof=1) / np.sqrt(len(smooth)) if len(smooth) > 1 else 0 * mu
        label = {
            "ppo": "SB3 PPO over parallel_env (SuperSuit)",
            "gaps-engine": "GAPS, coordinator train",
            "gaps-parallel": "GAPS (numpy) over parallel_env",
        }
        ax.plot(x, mu, color=colour, label=f"{label[way]} ({len(curves)} seeds)")
        ax.fill_between(x, mu - se, mu + se, color=colour, alpha=0.25, linewidth=0)
    ax.set_xlabel("episode")
    ax.set_ylabel(f"reward (cells East), mean of {win} episodes")
    ax.set_title("6 modules, T = 50: PPO over SuperSuit's vector env vs GAPS")
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right")
    fig.tight_layout()
    fig.savefig(os.path.join(a.out, "ppo-vs-gaps.png"))


if __name__ == "__main__":
    main()
