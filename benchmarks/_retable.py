"""Re-mark the knob tables printed by accuracy_cost.py with its current ★ / Pareto rules.

    python benchmarks/_retable.py OUTPUT.md > OUTPUT_remarked.md
    python benchmarks/_retable.py OUTPUT.md --plots    # also redraw docs/figures/accuracy_cost_*.png

(the plots from the printed, 2-digit numbers: e.g. after a --quick run overwrote them).

Parses each knob table row (wall time, convergence, errors (a)(b)(c)) and recomputes the last
column with accuracy_cost.recommend / pareto, so that a rule change does not need a re-run.
"""

import re
import sys

from accuracy_cost import meets_target, objectives, pareto  # noqa: F401  (same rules as the script)

ROW = re.compile(r"^\| (?P<sys>[^|]+) \| (?P<set>[^|]+) \| (?P<t>[\d.]+) s \([\d.]+\) \| [^|]+ \| (?P<conv>yes|NO) "
                 r"\| (?P<a>[^ ]+) \((?P<miss>\d+)/(?P<extra>\d+)\) \| (?P<bmax>[^ ]+) / (?P<brms>[^ ]+) "
                 r"\| (?P<c>[\d.]+) / (?P<edit>\d+) \| [^|]* \|$")


def flush(block, out):
    parsed = [(line, ROW.match(line)) for line in block]
    for system in dict.fromkeys(m["sys"] for _, m in parsed if m):
        idx = [i for i, (_, m) in enumerate(parsed) if m and m["sys"] == system]
        cmps = [{"a": float(parsed[i][1]["a"]), "missed": int(parsed[i][1]["miss"]),
                 "extra": int(parsed[i][1]["extra"]), "b_rms": float(parsed[i][1]["brms"]),
                 "c_frac": float(parsed[i][1]["c"])} for i in idx]
        times = [float(parsed[i][1]["t"]) for i in idx]
        conv = [parsed[i][1]["conv"] == "yes" for i in idx]
        front = pareto([objectives(t, c) for t, c in zip(times, cmps)])
        ok = [j for j in range(len(idx)) if meets_target(cmps[j], conv[j])]
        best = min(ok, key=lambda j: times[j]) if ok else min(
            range(len(idx)), key=lambda j: (cmps[j]["missed"], cmps[j]["a"], cmps[j]["b_rms"]))
        for j, i in enumerate(idx):
            mark = ("★ " if j == best else "") + ("P" if j in front else "")
            line = parsed[i][0]
            parsed[i] = (line[: line.rstrip().rstrip("|").rstrip().rfind("|") + 1] + f" {mark} |", None)
    out.extend(line for line, _ in parsed)


KNOB_NAMES = {"ΔL (fixed steps)": "step", "fmax": "fmax", "optimiser": "optimizer",
              "fixed vs adaptive stepping": "adaptive", "MW forces: contact vs gradient (reference: contact)": "forces"}


def redraw(path):
    from accuracy_cost import plot

    title, rows = None, []
    for line in open(path, encoding="utf-8").read().splitlines() + ["### end"]:
        if line.startswith("### "):
            if title in KNOB_NAMES and rows:
                plot(KNOB_NAMES[title], title, rows)
            title, rows = line[4:].strip(), []
            continue
        m = ROW.match(line)
        if m:
            rows.append({"system": m["sys"], "setting": m["set"],
                         "run": {"time": float(m["t"]), "converged": m["conv"] == "yes"},
                         "cmp": {"a": float(m["a"]), "missed": int(m["miss"]), "extra": int(m["extra"]),
                                 "b_rms": float(m["brms"]), "c_frac": float(m["c"])}})


def main(path):
    out, block = [], []
    for line in open(path, encoding="utf-8").read().splitlines():
        if ROW.match(line):
            block.append(line)
            continue
        if block:
            flush(block, out)
            block = []
        out.append(line)
    if block:
        flush(block, out)
    print("\n".join(out))


if __name__ == "__main__":
    if "--plots" in sys.argv:
        redraw(sys.argv[1])
    main(sys.argv[1])
