#!/usr/bin/env python3
"""Whole-process time of `dlograsp reconstruct`: binaries alternated per round, N rounds.
With two BINs, also the median of the per-round CPU difference (robust to the VM's drift).
Also the medians of the stage timings that `reconstruct` writes (diagnostics.timings_ms):
the undistortion map, the prepare of all views, the initialisation, the refinement cycles.
CPU time (user + system) and minor page faults are the child's own, from wait4's rusage.
usage: tools/reconstruct-time.py CAPTURE CONFIG N BIN [BIN...]
A BIN may be BIN@CONFIG: that binary with its own --config (e.g. one binary, two configurations)."""
import json, os, statistics, subprocess, sys, time
cap, config, n, bins = sys.argv[1], sys.argv[2], int(sys.argv[3]), sys.argv[4:]
times = {b: [] for b in bins}
cpu = {b: [] for b in bins}
faults = {b: [] for b in bins}
stages = {b: {} for b in bins}
os.makedirs("/tmp/perf14", exist_ok=True)
for r in range(n):
    for b in (bins if r % 2 == 0 else bins[::-1]):
        out = f"/tmp/perf14/out-{os.getpid()}.json"
        t0 = time.perf_counter()
        exe, _, own = b.partition("@")
        err = f"/tmp/perf14/err-{os.getpid()}.txt"
        with open(err, "wb") as errf:
            p = subprocess.Popen([exe, "reconstruct", cap, "--out", out, "--config", own or config],
                                 stdout=subprocess.DEVNULL, stderr=errf)
            _, status, ru = os.wait4(p.pid, 0)
        t1 = time.perf_counter()
        code = os.waitstatus_to_exitcode(status)
        if code not in (0, 3):
            sys.exit(f"{b}: exit {code}: {open(err).read()}")
        times[b].append((t1 - t0) * 1e3)
        cpu[b].append((ru.ru_utime + ru.ru_stime) * 1e3)
        faults[b].append(ru.ru_minflt)
        try:
            sums = {}
            for t in json.load(open(out))["diagnostics"]["timings_ms"]:
                key = t["stage"].split("[")[0]
                sums[key] = sums.get(key, 0.0) + t["ms"]
            for key, ms in sums.items():
                stages[b].setdefault(key, []).append(ms)
        except (OSError, KeyError, ValueError):
            pass
for b in bins:
    t = sorted(times[b])
    print(f"{b}: wall median {statistics.median(t):.1f} ms, min {t[0]:.1f}, max {t[-1]:.1f} (n={len(t)}); "
          f"cpu median {statistics.median(cpu[b]):.1f} ms, min {min(cpu[b]):.1f}; "
          f"minor page faults median {statistics.median(faults[b]):.0f}")
    if stages[b]:
        print("    stage medians (ms, summed over views): " + ", ".join(
            f"{k} {statistics.median(v):.1f}" for k, v in stages[b].items()))
if len(bins) == 2:
    # The VM's speed drifts between phases within a series; the per-round difference of the
    # alternated pair is robust to that where the medians of each are not.
    a, b = bins
    diff = [y - x for x, y in zip(cpu[a], cpu[b])]
    rel = [y / x - 1.0 for x, y in zip(cpu[a], cpu[b])]
    print(f"paired (second - first), CPU: median {statistics.median(diff):+.1f} ms "
          f"({100 * statistics.median(rel):+.1f} %) over {len(diff)} rounds")
