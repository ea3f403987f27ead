#!/usr/bin/env python3
"""The thesis' 42 scenes from `dlograsp bench` reports (issue 12).

The thesis ran 42 of the 54 scenes: Tube and Double-Tube on the patterned tablecloth were not
run (no detection). This reads one or more bench folders (their episodes.json), drops those 12
scenes, and prints per configuration: grasp success, the median over episodes of the median
reconstruction error, the medians of |x|, |y|, |z| of the grasp-point error, median coverage —
the figures the thesis reports — and the success per DLO × texture (Table 5.1).

Usage: tools/bench42.py OUT/bench-s1 [OUT/bench-s2 ...] [--all]   (--all: all 54 scenes)
"""
import json
import statistics
import sys
from collections import defaultdict


def thesis_ran(e):
    return not (e["dlo"] in ("tube", "double-tube") and e["texture"] == "tablecloth")


def med(xs):
    return statistics.median(xs) if xs else float("nan")


def main(argv):
    keep_all = "--all" in argv
    dirs = [a for a in argv if not a.startswith("--")]
    if not dirs:
        print(__doc__)
        return 2
    eps = []
    for d in dirs:
        with open(f"{d}/episodes.json") as f:
            eps += json.load(f)
    if not keep_all:
        eps = [e for e in eps if thesis_ran(e)]
    by_config = defaultdict(list)
    for e in eps:
        by_config[e["config"]].append(e)
    print(f"{len(dirs)} run(s): {', '.join(dirs)}; {'all 54' if keep_all else 'the 42'} scenes each\n")
    print("| configuration | grasp success | median error | median abs x | median abs y | median abs z | executed abs z | median coverage |")
    print("|---|---|---|---|---|---|---|---|")
    for config, es in by_config.items():
        ok = sum(e["success"] for e in es)
        err = [e["error_mm"][2] for e in es if e.get("error_mm")]
        g = [e["grasp_error_mm"] for e in es if e.get("grasp_error_mm")]
        # the grasp point executed (planned before a felt surface moved the estimate)
        p = [e.get("planned_grasp_error_mm") or e["grasp_error_mm"] for e in es if e.get("grasp_error_mm")]
        cov = [e["coverage"] for e in es if e.get("coverage") is not None]
        print(
            f"| {config} | {ok} / {len(es)} ({100 * ok / len(es):.0f} %) | {med(err):.1f} mm "
            f"| {med([abs(v[0]) for v in g]):.1f} mm | {med([abs(v[1]) for v in g]):.1f} mm "
            f"| {med([abs(v[2]) for v in g]):.1f} mm | {med([abs(v[2]) for v in p]):.1f} mm "
            f"| {100 * med(cov):.1f} % |"
        )
    for config, es in by_config.items():
        print(f"\n| {config} | Black | Wood | Tablecloth |\n|---|---|---|---|")
        for dlo in ("cable", "tube", "double-tube"):
            cells = []
            for tex in ("black", "wood", "tablecloth"):
                c = [e for e in es if e["dlo"] == dlo and e["texture"] == tex]
                cells.append(f"{sum(e['success'] for e in c)} / {len(c)}" if c else "—")
            print(f"| {dlo} | " + " | ".join(cells) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
