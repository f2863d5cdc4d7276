"""The VLM in the loop, drawn: three figures from three ``bt-companion bench --sweep`` runs.

Run the sweeps (README "The VLM in the loop" has the exact commands), then::

    .venv/bin/python benchmarks/plot_vlm_sweeps.py --group-size DIR --accuracy DIR --latency DIR -o OUT

and it writes, from each run's ``results.csv`` (episodes as they were run, nothing refitted):

- ``vlm_group_size.png``: SR (%) against group size, one line per reasoner (each simulated
  VLM preset and the offline reasoner), beside the paper's 95/90/80/75/40 % for 3-12 members;
- ``vlm_error_rate.png``: SR and CR (%) against the simulated VLM's error rate (1 - accuracy);
- ``vlm_latency.png``: ``vlm_steered_frac`` (mean, and min-max over episodes) against the
  modelled latency, with the fallback's share of the episode beside it.

It also prints each figure's numbers as a Markdown table, so the README quotes what the
picture shows. Error bars are the Wilson 95 % interval of a rate over its episodes: with 6 or
20 seeds a point is a few episodes, and the interval says how far it may be from the truth.
"""

from __future__ import annotations

import argparse
import csv
import functools
import math
import statistics
from collections import defaultdict
from collections.abc import Iterable
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from bt_companion.sim.scenario import load_scenario

#: The paper's success rate per group size (its group-size figure; Gemini 2.5 Flash Lite, 10 trials each).
PAPER_GROUP_SIZE_SR = {3: 95.0, 5: 90.0, 7: 80.0, 9: 75.0, 12: 40.0}


def read_rows(run_dir: Path) -> list[dict[str, str]]:
    with (run_dir / "results.csv").open(newline="", encoding="utf-8") as f:
        return list(csv.DictReader(f))


def _true(value: str) -> bool:
    return value.strip().lower() == "true"


def wilson(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """The Wilson score interval of k successes in n trials, in percent."""
    if n == 0:
        return (math.nan, math.nan)
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return 100 * max(0.0, centre - half), 100 * min(1.0, centre + half)


def rates(rows: Iterable[dict[str, str]], key: str, group: str | None = None
          ) -> dict[tuple[str, float], tuple[int, int, int]]:
    """(group value, key value) -> (episodes, successes, collisions)."""
    out: dict[tuple[str, float], list[int]] = defaultdict(lambda: [0, 0, 0])
    for r in rows:
        g = r.get(group, "") if group else ""
        x = float(r[key])
        cell = out[(g, x)]
        cell[0] += 1
        cell[1] += _true(r["success"])
        cell[2] += _true(r["collision"])
    return {k: (v[0], v[1], v[2]) for k, v in out.items()}


def plot_group_size(rows: list[dict[str, str]], path: Path) -> str:
    table = rates(rows, "sweep_group_size", "sweep_reasoner")
    reasoners = sorted({g for g, _ in table}, key=lambda g: (g == "offline", g))
    sizes = sorted({x for _, x in table})
    fig, ax = plt.subplots(figsize=(8, 5), dpi=110)
    ax.plot(list(PAPER_GROUP_SIZE_SR), list(PAPER_GROUP_SIZE_SR.values()), "k--", marker="s", lw=2,
            label="paper (real VLM, Gemini 2.5 Flash Lite)")
    lines = ["| reasoner | " + " | ".join(f"{int(s)} members" for s in sizes) + " |",
             "|---" * (len(sizes) + 1) + "|"]
    for i, g in enumerate(reasoners):
        shift = 0.12 * (i - (len(reasoners) - 1) / 2)  # side by side: equal rates would hide each other
        xs, ys, lo, hi, cells = [], [], [], [], []
        for s in sizes:
            n, k, c = table.get((g, s), (0, 0, 0))
            if not n:
                cells.append("-")
                continue
            a, b = wilson(k, n)
            xs.append(s + shift)
            ys.append(100 * k / n)
            lo.append(max(0.0, 100 * k / n - a))
            hi.append(max(0.0, b - 100 * k / n))
            cells.append(f"{100 * k / n:.0f} ({k}/{n})" + (f", CR {100 * c / n:.0f}" if c else ""))
        ax.errorbar(xs, ys, yerr=[lo, hi], marker="o", ms=4, lw=1, capsize=2, alpha=0.85,
                    label=f"simulated: {g}" if g != "offline" else "offline (geometric)")
        lines.append(f"| {g} | " + " | ".join(cells) + " |")
    n_eps = max(n for n, _, _ in table.values())
    ax.set(xlabel="group size (members)", ylabel="success rate (%)", ylim=(-5, 105), xticks=sizes,
           title=f"SR against group size ({n_eps} episodes a point; bars: 95 % Wilson)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="lower left")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return "\n".join(lines)


def plot_error_rate(rows: list[dict[str, str]], path: Path) -> str:
    table = rates(rows, "sweep_accuracy")
    accs = sorted({x for _, x in table}, reverse=True)
    errs = [100 * (1 - a) for a in accs]
    sr, cr, sr_err, cr_err = [], [], [[], []], [[], []]
    lines = ["| error rate | episodes | SR % | CR % |", "|---|---|---|---|"]
    for a in accs:
        n, k, c = table[("", a)]
        for value, count, ys, yerr in ((100 * k / n, k, sr, sr_err), (100 * c / n, c, cr, cr_err)):
            lo, hi = wilson(count, n)
            ys.append(value)
            yerr[0].append(max(0.0, value - lo))
            yerr[1].append(max(0.0, hi - value))
        lines.append(f"| {100 * (1 - a):.0f} % | {n} | {100 * k / n:.0f} | {100 * c / n:.0f} |")
    fig, ax = plt.subplots(figsize=(7, 4.5), dpi=110)
    ax.errorbar(errs, sr, yerr=sr_err, marker="o", capsize=3, label="success rate")
    ax.errorbar(errs, cr, yerr=cr_err, marker="x", capsize=3, color="tab:red", label="collision rate")
    ax.set(xlabel="share of wrong VLM answers (%)", ylabel="%", ylim=(-5, 105),
           title="SR and CR against the VLM's error rate (s1-s5)")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return "\n".join(lines)


@functools.cache
def _duration(scenario: str) -> float:
    return float(load_scenario(scenario).duration_s)


def plot_latency(rows: list[dict[str, str]], path: Path) -> str:
    by: dict[float, list[dict[str, str]]] = defaultdict(list)
    for r in rows:
        by[float(r["sweep_latency"])].append(r)
    xs = sorted(by)
    mean, lo, hi, fb, sr = [], [], [], [], []
    lines = ["| latency | episodes | vlm_steered_frac mean (min-max) | fallback share | SR % |",
             "|---|---|---|---|---|"]
    for x in xs:
        steer = [float(r["vlm_steered_frac"]) for r in by[x]]
        share = [float(r["fallback_s"]) / _duration(r["scenario"])
                 for r in by[x] if r.get("fallback_s") not in (None, "", "None")]
        m = statistics.fmean(steer)
        mean.append(m)
        lo.append(m - min(steer))
        hi.append(max(steer) - m)
        fb.append(statistics.fmean(share) if share else math.nan)
        sr.append(100 * sum(_true(r["success"]) for r in by[x]) / len(by[x]))
        lines.append(f"| {x:g} s | {len(steer)} | {m:.2f} ({min(steer):.2f}-{max(steer):.2f}) | "
                     f"{fb[-1]:.2f} | {sr[-1]:.0f} |")
    fig, ax = plt.subplots(figsize=(7, 4.5), dpi=110)
    ax.errorbar(xs, mean, yerr=[lo, hi], marker="o", capsize=3, label="vlm_steered_frac (min-max)")
    ax.plot(xs, fb, marker="x", color="tab:gray", label="fallback share of the episode")
    ax.axhline(0.8, color="tab:green", ls=":", label="0.8 (issue 13's bar)")
    ax.set(xlabel="VLM latency (s, fixed)", ylabel="share of ticks / of time", ylim=(-0.05, 1.05),
           title="How much a slow VLM steers (s1-s5, all answers right)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--group-size", type=Path, help="bench -o DIR of the group_size x reasoner sweep")
    ap.add_argument("--accuracy", type=Path, help="bench -o DIR of the accuracy sweep")
    ap.add_argument("--latency", type=Path, help="bench -o DIR of the latency sweep")
    ap.add_argument("-o", "--out", type=Path, required=True)
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    for run_dir, fn, name in ((args.group_size, plot_group_size, "vlm_group_size.png"),
                              (args.accuracy, plot_error_rate, "vlm_error_rate.png"),
                              (args.latency, plot_latency, "vlm_latency.png")):
        if run_dir is None:
            continue
        print(f"## {name} (from {run_dir / 'results.csv'})\n")
        print(fn(read_rows(run_dir), args.out / name))
        print()


if __name__ == "__main__":
    main()
