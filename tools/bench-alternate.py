#!/usr/bin/env python3
"""One criterion benchmark in several bench binaries, alternated per round (issue 14).

On the shared 2-core machine the same binary's figure moves by a third with the other sessions'
load; alternating the binaries round by round puts each comparison under the same load. Build
each version's bench binary (`cargo bench -p dlo-core --bench undistort --no-run`, copy the
executable it names), then e.g.
    tools/bench-alternate.py 3 undistort_map_cpu/new /tmp/ud-main /tmp/ud-branch
Prints per round and binary the load average, criterion's mean (with its interval) and the
median and minimum per iteration over the samples (from criterion's sample.json).
usage: tools/bench-alternate.py ROUNDS GROUP/FUNCTION BIN [BIN...]"""
import json, os, re, statistics, subprocess, sys
rounds, bench, bins = int(sys.argv[1]), sys.argv[2], sys.argv[3:]
home = "/tmp/bench-alternate"
env = dict(os.environ, CRITERION_HOME=home)
for r in range(1, rounds + 1):
    for b in bins:
        load = open("/proc/loadavg").read().split()[0]
        p = subprocess.run([b, "--bench", f"^{bench}$", "--warm-up-time", "0.5",
                            "--measurement-time", "3"], env=env, capture_output=True, text=True)
        m = re.search(r"time:\s*\[([^\]]*)\]", p.stdout)
        if p.returncode != 0 or not m:
            sys.exit(f"{b}: exit {p.returncode}: {p.stderr}")
        d = json.load(open(f"{home}/{bench}/new/sample.json"))
        per = [t / i / 1e6 for t, i in zip(d["times"], d["iters"])]
        print(f"round {r} {os.path.basename(b)} load {load}: mean [{m.group(1)}], "
              f"median {statistics.median(per):.2f} ms, min {min(per):.2f} ms (n={len(per)})")
