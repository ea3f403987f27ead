#!/usr/bin/env python3
"""The ablation table of docs/results.md (issue 12, part 1) from `dlograsp bench` folders.

Usage: tools/ablation.py LABEL=DIR [LABEL=DIR ...]

One row per folder: for each configuration in it, grasp success on the thesis' 42 scenes (and
on all 54), the median over episodes of the median reconstruction error, and the median |z| of
the grasp-point error, both on the 42 scenes (see tools/bench42.py).
"""
import json
import statistics
import sys


def thesis_ran(e):
    return not (e["dlo"] in ("tube", "double-tube") and e["texture"] == "tablecloth")


def figures(eps):
    e42 = [e for e in eps if thesis_ran(e)]
    ok42 = sum(e["success"] for e in e42)
    ok54 = sum(e["success"] for e in eps)
    err = [e["error_mm"][2] for e in e42 if e.get("error_mm")]
    z = [abs(e["grasp_error_mm"][2]) for e in e42 if e.get("grasp_error_mm")]
    med = lambda xs: statistics.median(xs) if xs else float("nan")
    return f"{ok42}/42 ({ok54}/54) | {med(err):.1f} | {med(z):.1f}"


def main(argv):
    if not argv:
        print(__doc__)
        return 2
    rows = []
    configs = []
    for arg in argv:
        label, d = arg.split("=", 1)
        with open(f"{d}/episodes.json") as f:
            eps = json.load(f)
        by = {}
        for e in eps:
            by.setdefault(e["config"], []).append(e)
        for c in by:
            if c not in configs:
                configs.append(c)
        rows.append((label, by))
    head = " | ".join(f"{c}: success | {c}: error mm | {c}: \\|z\\| mm" for c in configs)
    print(f"| errors | {head} |")
    print("|---|" + "---|" * (3 * len(configs)))
    for label, by in rows:
        cells = " | ".join(figures(by[c]) if c in by else "— | — | —" for c in configs)
        print(f"| {label} | {cells} |")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
