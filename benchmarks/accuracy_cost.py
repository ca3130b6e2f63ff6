"""What accuracy costs in time (issue 5): one knob at a time against a converged reference.

    python benchmarks/accuracy_cost.py [--quick] [--only SECTION,...]

For MW N = 10 at k/γ = 0.1 and 0.4 and soft spheres at k/k_b = 0.4, a compression
L = START → END is run at a baseline and with one knob changed at a time; each run is
compared with a converged reference (ΔL = 0.0125, fmax = 1e-8, transitions to 1e-3) by

  (a) transition lengths: each reference transition matched with the nearest one of the run with
      the same (from, to) labels within MATCH_WINDOW = 0.1 D; max |ΔL| (D) over the matched
      ones, plus the number missed / extra;
  (b) cap force curve: upper cap force interpolated onto the reference's L grid; max and
      RMS absolute difference (force unit: γD or k_b·D);
  (c) structure sequence: fraction of reference grid points whose label (nearest recorded
      step) is the same, and the edit distance of the de-duplicated label sequences.

Other sections: models (MW vs soft spheres with k_b = γ/2 vs hard spheres), the exact contact
solve + ASE vs the paper's iterative scheme, MW vs Young–Laplace, a cProfile split and the
growth with N.  Prints Markdown tables; writes docs/figures/accuracy_cost_*.png.
Wall times are single runs on a shared machine: the 1-min load average is printed next to them.
"""

import argparse
import cProfile
import io
import os
import pstats
import sys
import time
import warnings

from _common import machine, per_call  # pins BLAS threads before numpy

import numpy as np

from ase_bubbles.hardspheres import hard_sphere_length
from ase_bubbles.kernels.paper_scheme import compress_paper_scheme
from ase_bubbles.structures import classify
from ase_bubbles.protocol.sweep import sweep
from ase_bubbles.system import make_system
from ase_bubbles.young_laplace import mw_indentation_error

warnings.simplefilter("ignore")  # ModelValidityWarning / unconverged steps: reported in the tables instead

FIG = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "docs", "figures")
START = 10.0
BASE = dict(step=0.05, fmax=1e-6, optimizer="newton", min_step=None, forces="contact", tol=2e-3)
REF = dict(step=0.0125, fmax=1e-8, optimizer="newton", min_step=None, forces="contact", tol=1e-3)


def load():
    return os.getloadavg()[0]


# ----------------------------------------------------------------------------- runs
def run(model, k, end, step, fmax, optimizer, min_step, forces, tol, n=10):
    """One sweep; returns what the comparisons need (lengths in D)."""
    params = {"forces": forces} if model == "mw" else {}
    atoms = make_system(model, n, k, **params)
    l0 = load()
    t0 = time.perf_counter()
    res = sweep(atoms, to=end, step=step, fmax=fmax, optimizer=optimizer, min_step=min_step,
                transition_tol=tol)
    wall = time.perf_counter() - t0
    d = res.data
    trans = list(zip(d.get("transition_from", []), d.get("transition_to", []), d.get("transition_length", [])))
    return {"time": wall, "load": 0.5 * (l0 + load()), "L": np.asarray(d["length"]),
            "F": np.asarray(d["cap_force"])[:, 1], "labels": list(d["structure"]), "trans": trans,
            "converged": bool(np.all(d["converged"])), "steps": len(d["length"]),
            "opt_steps": int(np.sum(d["optimizer_steps"])), "frames": res.frames, "model": model, "k": k}


#: Largest distance (D) at which a transition of a run is matched with a reference transition of
#: the same labels: two grid steps of the baseline.  Farther ones count as missed and extra.
MATCH_WINDOW = 0.1


def match_transitions(ref, run):
    """Pairs (reference, run) of transitions with equal (from, to) labels, nearest first, one-to-one,
    closer than :data:`MATCH_WINDOW`; returns (pairs, missed, extra)."""
    candidates = sorted((abs(x - y), i, j) for i, (a, b, x) in enumerate(ref) for j, (c, d, y) in enumerate(run)
                        if (a, b) == (c, d) and abs(x - y) <= MATCH_WINDOW)
    used_i, used_j, pairs = set(), set(), []
    for _, i, j in candidates:
        if i not in used_i and j not in used_j:
            used_i.add(i)
            used_j.add(j)
            pairs.append((float(ref[i][2]), float(run[j][2])))
    return pairs, len(ref) - len(pairs), len(run) - len(pairs)


def _keyed(trans):
    """{(from, to, occurrence): length} of a transition list (occurrence counts repeats of a label pair)."""
    seen, out = {}, {}
    for a, b, length in trans:
        key = (a, b, seen.get((a, b), 0))
        seen[(a, b)] = key[2] + 1
        out[key] = float(length)
    return out


def edit_distance(a, b):
    d = np.arange(len(b) + 1)
    for i, x in enumerate(a, 1):
        prev, d[0] = d.copy(), i
        for j, y in enumerate(b, 1):
            d[j] = min(prev[j] + 1, d[j - 1] + 1, prev[j - 1] + (x != y))
    return int(d[-1])


def dedup(labels):
    return [x for i, x in enumerate(labels) if i == 0 or x != labels[i - 1]]


def compare(r, ref):
    """Errors (a), (b), (c) of run ``r`` against ``ref``."""
    pairs, missed, extra = match_transitions(ref["trans"], r["trans"])
    err_a = max((abs(x - y) for x, y in pairs), default=float("nan"))
    grid = ref["L"]
    mask = (grid <= r["L"].max() + 1e-9) & (grid >= r["L"].min() - 1e-9)
    order = np.argsort(r["L"])
    f = np.interp(grid[mask], r["L"][order], r["F"][order])
    diff = np.abs(f - ref["F"][mask])
    nearest = np.abs(grid[mask][:, None] - r["L"][None, :]).argmin(axis=1)
    same = np.mean([r["labels"][j] == lab for j, lab in zip(nearest, np.asarray(ref["labels"])[mask])])
    return {"a": err_a, "missed": missed, "extra": extra, "b_max": float(diff.max()),
            "b_rms": float(np.sqrt(np.mean(diff ** 2))), "c_frac": float(same),
            "c_edit": edit_distance(dedup(r["labels"]), dedup(ref["labels"]))}


#: Accuracy target of the ★ recommendation: transitions to ±0.002 D with none missed, cap force
#: RMS error ≤ 2e-3 force units, ≥ 98 % of the reference grid with the same label, all steps converged.
TARGET = {"a": 2e-3, "b_rms": 2e-3, "c_frac": 0.98}


def pareto(points):
    """Indices not dominated in any tuple of objectives (all minimised; nan counts as worst)."""
    pts = [tuple(np.inf if not np.isfinite(v) else v for v in p) for p in points]
    return {i for i, p in enumerate(pts)
            if not any(all(x <= y for x, y in zip(q, p)) and any(x < y for x, y in zip(q, p)) for q in pts)}


def objectives(time_s, c):
    """(time, (a) + missed transitions, (b) RMS, 1 − (c)) of one run: what the Pareto front is over."""
    return (time_s, c["a"] + c["missed"] + c["extra"], c["b_rms"], 1.0 - c["c_frac"])


def meets_target(c, converged):
    return (converged and c["missed"] == 0 and c["a"] <= TARGET["a"] + 1e-12 and c["b_rms"] <= TARGET["b_rms"]
            and c["c_frac"] >= TARGET["c_frac"])


def recommend(rows):
    """Fastest run meeting :data:`TARGET`; else the most accurate (fewest missed, then (a), then (b))."""
    ok = [i for i, r in enumerate(rows) if meets_target(r["cmp"], r["run"]["converged"])]
    if ok:
        return min(ok, key=lambda i: rows[i]["run"]["time"])
    return min(range(len(rows)), key=lambda i: (rows[i]["cmp"]["missed"], rows[i]["cmp"]["a"], rows[i]["cmp"]["b_rms"]))


def table(title, rows):
    print(f"\n### {title}\n")
    print("| system | setting | wall time (load) | steps / opt. steps | conv. | (a) max abs ΔL_trans (missed/extra) "
          "| (b) cap force max / RMS | (c) same label / edit dist. | |")
    print("|---|---|---:|---:|---|---:|---:|---:|---|")
    systems = list(dict.fromkeys(r["system"] for r in rows))
    for s in systems:
        sub = [r for r in rows if r["system"] == s]
        front = pareto([objectives(r["run"]["time"], r["cmp"]) for r in sub])
        best = recommend(sub)
        for i, r in enumerate(sub):
            c, x = r["cmp"], r["run"]
            mark = ("★ " if i == best else "") + ("P" if i in front else "")
            print(f"| {s} | {r['setting']} | {x['time']:.1f} s ({x['load']:.1f}) | {x['steps']} / {x['opt_steps']} "
                  f"| {'yes' if x['converged'] else 'NO'} | {c['a']:.2g} ({c['missed']}/{c['extra']}) "
                  f"| {c['b_max']:.2g} / {c['b_rms']:.2g} | {c['c_frac']:.3f} / {c['c_edit']} | {mark} |")
    sys.stdout.flush()


def plot(name, title, rows):
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.8))
    metrics = [("a", "(a) max |ΔL| transitions (D)"), ("b_rms", "(b) RMS cap-force error"),
               ("c_frac", "(c) 1 − fraction same label")]
    for s, colour in zip(dict.fromkeys(r["system"] for r in rows), ("C0", "C1", "C2", "C3")):
        sub = [r for r in rows if r["system"] == s]
        for ax, (key, label) in zip(axes, metrics):
            t = np.array([r["run"]["time"] for r in sub])
            e = np.array([(1 - r["cmp"][key]) if key == "c_frac" else r["cmp"][key] for r in sub])
            e = np.where(np.isfinite(e), np.maximum(e, 1e-9), np.nan)
            ax.scatter(t, e, color=colour, label=s)
            for ti, ei, r in zip(t, e, sub):
                if np.isfinite(ei):
                    ax.annotate(r["setting"], (ti, ei), fontsize=7, xytext=(3, 2), textcoords="offset points")
            front = sorted(pareto(list(zip(t, np.nan_to_num(e, nan=np.inf)))), key=lambda i: t[i])
            ax.plot(t[front], e[front], color=colour, lw=1, alpha=0.6)
            ax.set_xscale("log")
            ax.set_yscale("log")
            ax.set_xlabel("wall time (s)")
            ax.set_ylabel(label)
    axes[0].legend(fontsize=7)
    fig.suptitle(title + " — lines: Pareto front (time vs error); 1e-9 = exact agreement", fontsize=9)
    fig.tight_layout()
    fig.savefig(os.path.join(FIG, f"accuracy_cost_{name}.png"), dpi=110)
    plt.close(fig)


# ----------------------------------------------------------------------------- knobs
def knob_study(systems, end, knobs):
    refs, base = {}, {}
    for s, (model, k) in systems.items():
        refs[s] = run(model, k, end, **REF)
        base[s] = run(model, k, end, **BASE)
        r = refs[s]
        print(f"reference {s}: {r['time']:.1f} s (load {r['load']:.1f}), {r['steps']} steps, converged "
              f"{r['converged']}, transitions: " + ", ".join(f"{a}→{b} {x:.4f}" for a, b, x in r["trans"]))
        sys.stdout.flush()
    for kname, (title, settings) in knobs.items():
        rows = []
        for s, (model, k) in systems.items():
            for label, change in settings:
                if kname == "forces" and model != "mw":
                    continue
                cfg = {**BASE, **change}
                r = base[s] if cfg == BASE else run(model, k, end, **cfg)
                rows.append({"system": s, "setting": label + (" (baseline)" if cfg == BASE else ""),
                             "run": r, "cmp": compare(r, refs[s])})
        table(title, rows)
        plot(kname, title, rows)
    return refs, base


def model_study(refs, end):
    """MW reference vs soft spheres (k/k_b = 2 k/γ) at baseline settings vs hard-sphere exits."""
    print("\n### Models: MW reference vs soft spheres (k_b = γ/2: k/k_b = 2 k/γ) vs hard spheres (k → 0)\n")
    print("Transition lengths (D). Hard spheres: a structure S can be compressed no further than its "
          "Table A1 length, so its exit (S → next) is compared with L_hs(S) (straight: L_hs = N).\n")
    print("| MW k/γ | transition | MW reference | soft (k/k_b = 2k/γ, baseline) | hard spheres L_hs(from) |")
    print("|---|---|---:|---:|---:|")
    hs_name = {"straight": None, "doublet": "doublet", "zipper": "zipper_end_corrected",
               "2-2-0-A": "2-2-0-A", "2-2-0-B": "2-2-0-B", "3-2-1": "3-2-1", "3-3-0": "3-3-0"}
    out = []
    for s, ref in refs.items():
        if ref["model"] != "mw":
            continue
        soft = run("soft", 2 * ref["k"], end, **BASE)
        soft["F"] = 0.5 * soft["F"]  # k_b·D → γD with k_b = γ/2
        ks = _keyed(soft["trans"])
        for key, length in _keyed(ref["trans"]).items():
            a, b, occ = key
            hs = ""
            if a in hs_name and occ == 0:
                hs = f"{10.0 if hs_name[a] is None else hard_sphere_length(hs_name[a], 10):.4f}"
            other = f"{ks[key]:.4f}" if key in ks else "—"
            print(f"| {ref['k']} | {a} → {b} | {length:.4f} | {other} | {hs} |")
        c = compare(soft, ref)
        out.append((ref["k"], soft, c))
    for k, soft, c in out:
        print(f"\nsoft k/k_b = {2 * k} vs MW k/γ = {k}: {soft['time']:.1f} s (load {soft['load']:.1f}); cap force "
              f"max/RMS diff {c['b_max']:.3g}/{c['b_rms']:.3g} (soft forces converted to γD with k_b = γ/2); same label {c['c_frac']:.3f}; edit distance {c['c_edit']}")
    sys.stdout.flush()


# ----------------------------------------------------------------------------- paper scheme
def paper_vs_exact(end, step, thresholds):
    """N = 10, k/γ = 0.4, L = 10 → end: the paper's scheme against sweep() on the same grid."""
    n, k = 10, 0.4
    lengths = np.round(np.arange(START, end - 1e-9, -step), 10)
    print(f"\n### Exact contact solve + ASE vs the paper's scheme (MW N = {n}, k/γ = {k}, "
          f"L = {START} → {end}, ΔL = {step})\n")
    ref = run("mw", k, end, **REF)
    gridref = {"L": ref["L"], "F": ref["F"], "labels": ref["labels"], "trans": ref["trans"]}
    rows = []

    def summarise(name, wall, ld, L, F, labels, trans, conv):
        r = {"time": wall, "load": ld, "L": np.asarray(L), "F": np.asarray(F), "labels": list(labels),
             "trans": trans, "converged": conv}
        c = compare(r, gridref)
        rows.append((name, r, c))

    for thr in thresholds:
        l0 = load()
        t0 = time.perf_counter()
        results = compress_paper_scheme(n, k, 2 * lengths, jitter=1e-3, seed=0, threshold=thr)
        wall = time.perf_counter() - t0
        L, F, labels = [], [], []
        for res in results:
            pos = res.centres / 2.0
            loaded = res.forces > 0
            contacts = [tuple(p) for p in np.asarray(res.pairs)[loaded]]
            labels.append(classify(pos, L=res.length / 2.0, contacts=contacts, axis=(0.0, 0.0)).label)
            L.append(res.length / 2.0)
            F.append(res.cap_forces[1] / 2.0)
        # transitions to the grid resolution: midpoint of the bracket
        trans = [(labels[i - 1], labels[i], 0.5 * (L[i - 1] + L[i])) for i in range(1, len(L))
                 if labels[i] != labels[i - 1]]
        iters = sum(r.iterations for r in results)
        summarise(f"paper scheme, threshold {thr:g} γR ({len(results)} steps, {iters} iterations)", wall,
                  0.5 * (l0 + load()), L, F, labels, trans, all(r.converged for r in results))
    for opt, tol in (("newton", None), ("lbfgs", None), ("fire", None), ("newton", 2e-3)):
        atoms = make_system("mw", n, k)
        l0 = load()
        t0 = time.perf_counter()
        res = sweep(atoms, to=end, step=step, fmax=1e-6, optimizer=opt, transition_tol=tol)
        wall = time.perf_counter() - t0
        d = res.data
        if tol is None:
            labs = list(d["structure"])
            trans = [(labs[i - 1], labs[i], 0.5 * (d["length"][i - 1] + d["length"][i]))
                     for i in range(1, len(labs)) if labs[i] != labs[i - 1]]
        else:
            trans = list(zip(d["transition_from"], d["transition_to"], d["transition_length"]))
        summarise(f"exact solve + {opt}, fmax 1e-6" + (f", transitions bisected to {tol}" if tol else
                                                     ", transitions = grid midpoints"),
                  wall, 0.5 * (l0 + load()), d["length"], d["cap_force"][:, 1], d["structure"], trans,
                  bool(np.all(d["converged"])))
    print(f"Reference: sweep ΔL = {REF['step']}, fmax {REF['fmax']}, transitions to {REF['tol']}: " +
          ", ".join(f"{a}→{b} {x:.4f}" for a, b, x in ref["trans"]) + "\n")
    print("| method | wall time (load) | all converged | transitions found (L, D) | (a) max abs ΔL (missed/extra) "
          "| (b) cap force max / RMS (γD) | (c) same label |")
    print("|---|---:|---|---|---:|---:|---:|")
    for name, r, c in rows:
        tr = "; ".join(f"{a}→{b} {x:.3f}" for a, b, x in r["trans"])
        print(f"| {name} | {r['time']:.1f} s ({r['load']:.1f}) | {r['converged']} | {tr} | {c['a']:.2g} "
              f"({c['missed']}/{c['extra']}) | {c['b_max']:.2g} / {c['b_rms']:.2g} | {c['c_frac']:.3f} |")
    exact = next(r for name, r, c in rows if name.startswith("exact solve + newton"))
    for name, r, c in rows:
        if name.startswith("paper") and len(r["L"]) == len(exact["L"]):
            print(f"\nSame grid, pointwise: {name.split(' (')[0]} vs exact solve + newton: max |ΔF_cap| = "
                  f"{np.abs(r['F'] - exact['F']).max():.2g} γD, labels equal at "
                  f"{np.mean([a == b for a, b in zip(r['labels'], exact['labels'])]):.3f} of the steps")
    sys.stdout.flush()
    return rows


# ----------------------------------------------------------------------------- model error
def model_error(refs):
    print("\n### Model error: MW vs exact Young–Laplace (bubble between two plates)\n")
    seen = []
    for s, ref in refs.items():
        if ref["model"] != "mw":
            continue
        atoms = make_system("mw", 10, ref["k"])
        fmaxc = []
        for fr in ref["frames"][::4]:
            atoms.positions = fr.positions
            atoms.cell = fr.cell
            atoms.get_forces()
            fmaxc.append(atoms.calc.results["max_contact_force"])
        seen.append((s, float(np.max(ref["F"])), float(np.median(fmaxc)), float(np.max(fmaxc))))
    forces = [0.01, 0.03, 0.05, 0.1, 0.15, 0.3, 0.5]
    errs = mw_indentation_error(2 * np.asarray(forces))  # γD → γR
    print("| f (γD) | " + " | ".join(f"{f:g}" for f in forces) + " |")
    print("|---|" + "---:|" * len(forces))
    print("| MW indentation error | " + " | ".join(f"{100 * e:.2f} %" for e in errs) + " |")
    print("\nForces seen in the reference sweeps (γD):\n")
    print("| system | max cap force | median / max of the largest contact force | MW error at that max |")
    print("|---|---:|---:|---:|")
    for s, fc, med, mx in seen:
        print(f"| {s} | {fc:.3f} | {med:.3f} / {mx:.3f} | {100 * mw_indentation_error(2 * mx):.1f} % |")
    sys.stdout.flush()


# ----------------------------------------------------------------------------- profile and N
def profile(end):
    print(f"\n### Where the time goes (cProfile, MW N = 10 k/γ = 0.4, L = 10 → {end}, baseline settings)\n")
    atoms = make_system("mw", 10, 0.4)
    prof = cProfile.Profile()
    l0 = load()
    t0 = time.perf_counter()
    prof.enable()
    sweep(atoms, to=end, step=BASE["step"], fmax=BASE["fmax"], optimizer=BASE["optimizer"],
          transition_tol=BASE["tol"])
    prof.disable()
    wall = time.perf_counter() - t0
    st = pstats.Stats(prof, stream=io.StringIO())
    cum, calls = {}, {}
    for (fn, line, name), (cc, nc, tt, ct, callers) in st.stats.items():
        key = (os.path.basename(fn), name)
        cum[key] = cum.get(key, 0.0) + ct
        calls[key] = calls.get(key, 0) + nc
    total = st.total_tt
    parts = [
        ("whole sweep (profiled)", ("sweep.py", "sweep")),
        ("ASE optimiser runs (relax, force calls included)", ("relaxation.py", "relax")),
        ("force Jacobians (stability.hessian: analytic for MW contact forces)", ("stability.py", "hessian")),
        ("Newton steps (PseudoTransient.step, its Jacobians included)", ("optimize.py", "step")),
        ("stability check (lowest_mode: eig of the Jacobian)", ("stability.py", "lowest_mode")),
        ("leaving saddles (the relaxation flow from the saddle)", ("relaxation.py", "descend")),
        ("structural events refereed by the flow", ("continuation.py", "_referee")),
        ("transition bisection", ("transitions.py", "locate_transitions")),
        ("structure classification", ("structures.py", "classify")),
        ("calculator compute() (kernel + wrapper)", ("morsewitten.py", "compute")),
        ("kernel: solve_contacts", ("contacts.py", "solve_contacts")),
        ("ASE Atoms.get_forces (whole call chain)", ("atoms.py", "get_forces")),
    ]
    print(f"Profiled wall time {wall:.1f} s (profiler overhead included), load {l0:.1f}. Cumulative times "
          "are inclusive and overlap (the bisection contains relaxations and stability checks).\n")
    print("| part | cumulative time | share | calls |")
    print("|---|---:|---:|---:|")
    for label, key in parts:
        if key in cum:
            print(f"| {label} | {cum[key]:.2f} s | {100 * cum[key] / total:.0f} % | {calls[key]} |")
    kernel = cum.get(("contacts.py", "solve_contacts"), 0.0)
    calc = cum.get(("morsewitten.py", "compute"), 0.0)
    getf = cum.get(("atoms.py", "get_forces"), 0.0)
    opt = cum.get(("relaxation.py", "relax"), 0.0)
    print(f"\nDerived: ASE overhead per force call (get_forces − compute) ≈ {getf - calc:.2f} s in total; "
          f"wrapper around the kernel (compute − solve_contacts) ≈ {calc - kernel:.2f} s.")
    st2 = pstats.Stats(prof, stream=(buf := io.StringIO()))
    st2.sort_stats("tottime").print_stats(12)
    print("\nTop 12 by own time:\n\n```")
    print("\n".join(line for line in buf.getvalue().splitlines()[6:] if line.strip()))
    print("```")
    _ = opt
    sys.stdout.flush()


def scaling(sizes, nsteps):
    print("\n### Growth with N (MW k/γ = 0.4, buckled chain prepared at L = 0.9 N, then "
          "a timed compression by `steps` × 0.05 D, fmax 1e-6, the default optimiser 'auto': newton up to "
          "N = 200, FIRE beyond)\n")
    print("| N | force call (calculator, new geometry) | sweep steps | time per sweep step, stability on "
          "| per step, stability off | load |")
    print("|---:|---:|---:|---:|---:|---:|")
    for n in sizes:
        step = 0.05
        l0 = 0.9 * n  # past the buckling threshold (≈ 0.926 N at k/γ = 0.4)
        to = l0 - nsteps * step
        atoms = make_system("mw", n, 0.4, perturbation=1e-2, seed=1)
        sweep(atoms, to=l0, step=0.025 * n, fmax=1e-5, optimizer="lbfgs", stability=False)  # untimed preparation

        def call():
            atoms.positions[0, 0] += 1e-9
            atoms.get_forces()

        fc = per_call(call, min_time=0.3, min_reps=3)
        times = {}
        for stab in (True, False):
            a = atoms.copy()
            a.calc = type(atoms.calc)(**atoms.calc.parameters)
            # with the check (ARPACK on finite-difference products beyond 3N = 600), time one step at N = 300
            stop = l0 - step if (stab and n >= 300) else to
            t0 = time.perf_counter()
            res = sweep(a, to=stop, step=step, fmax=1e-6, stability=stab)
            times[stab] = (time.perf_counter() - t0) / (len(res.length) - 1)
        print(f"| {n} | {fc * 1e3:.2f} ms | {nsteps} | {times[True]:.2f} s | {times[False]:.2f} s | {load():.1f} |")
        sys.stdout.flush()


def column(ks, end, repeats=3):
    """One MW column of the diagram at baseline settings (transitions to ±BASE['tol']), repeated."""
    print(f"\n### One MW N = 10 column, L = {START} → {end}, baseline settings (transitions to ±{BASE['tol']}), "
          f"{repeats} repeats\n")
    print("| k/γ | wall time: min / median / max (load) | recorded steps | optimiser steps | converged | transitions |")
    print("|---:|---:|---:|---:|---|---|")
    for k in ks:
        runs = [run("mw", k, end, **BASE) for _ in range(repeats)]
        t = sorted(r["time"] for r in runs)
        r = runs[0]
        tr = "; ".join(f"{a}→{b} {x:.3f}" for a, b, x in r["trans"])
        print(f"| {k} | {t[0]:.1f} / {t[len(t) // 2]:.1f} / {t[-1]:.1f} s ({r['load']:.1f}) | {r['steps']} "
              f"| {r['opt_steps']} | {all(x['converged'] for x in runs)} | {tr} |")
        sys.stdout.flush()


def full_diagram(ks, end, workers=2):
    """The N = 10 MW diagram (Figure 3): one column per k, ``workers`` processes, baseline settings."""
    import tempfile

    from ase_bubbles.protocol.diagram import diagram

    print(f"\n### The N = 10 MW diagram: {len(ks)} k/γ values, L = {START} → {end}, {workers} workers\n")
    with tempfile.TemporaryDirectory() as tmp:
        l0 = load()
        t0 = time.perf_counter()
        result = diagram("mw", 10, ks, to=end, step=BASE["step"], transition_tol=BASE["tol"], fmax=BASE["fmax"],
                         optimizer=BASE["optimizer"], workers=workers, out=os.path.join(tmp, "diagram.h5"))
        wall = time.perf_counter() - t0
    conv = all(bool(np.all(c.data["converged"])) for c in result.columns)
    print(f"wall time {wall:.1f} s (load {l0:.1f} → {load():.1f}), {len(result.columns)} columns, all converged: {conv}")
    sys.stdout.flush()


# ----------------------------------------------------------------------------- main
def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--only", default="knobs,models,paper,error,column,diagram,profile,scaling")
    args = ap.parse_args()
    only = set(args.only.split(","))
    if args.quick:  # a smoke test: keep the documented figures
        global FIG
        import tempfile

        FIG = tempfile.mkdtemp(prefix="accuracy_cost_quick_")
    os.makedirs(FIG, exist_ok=True)
    print(machine())
    print(f"load average at start: {os.getloadavg()}")
    print(f"baseline: {BASE}; reference: {REF}")
    t_all = time.perf_counter()
    if args.quick:
        systems = {"MW k/γ=0.4": ("mw", 0.4)}
        end = 8.5
        knobs = {
            "step": ("ΔL", [("ΔL=0.1", {"step": 0.1}), ("ΔL=0.05", {})]),
            "optimizer": ("optimiser", [("newton", {}), ("fire", {"optimizer": "fire"})]),
        }
    else:
        systems = {"MW k/γ=0.1": ("mw", 0.1), "MW k/γ=0.4": ("mw", 0.4), "soft k/k_b=0.4": ("soft", 0.4)}
        end = 3.0
        knobs = {
            "step": ("ΔL (fixed steps)", [(f"ΔL={s}", {"step": s}) for s in (0.1, 0.05, 0.025)]),
            "fmax": ("fmax", [(f"fmax={f:g}", {"fmax": f}) for f in (1e-4, 1e-5, 1e-6, 1e-8)]),
            "optimizer": ("optimiser", [(o, {"optimizer": o}) for o in ("newton", "fire", "bfgs", "lbfgs")]),
            "adaptive": ("fixed vs adaptive stepping", [
                ("fixed ΔL=0.05", {}), ("adaptive 0.2 → 0.0125", {"step": 0.2, "min_step": 0.0125}),
                ("adaptive 0.1 → 0.025", {"step": 0.1, "min_step": 0.025})]),
            "forces": ("MW forces: contact vs gradient (reference: contact)",
                       [("contact", {}), ("gradient", {"forces": "gradient"})]),
        }
    if "knobs" in only or "models" in only or "error" in only:
        refs, _ = knob_study(systems, end, knobs if "knobs" in only else {})
    if "models" in only:
        model_study(refs, end)
    if "error" in only:
        model_error(refs)
    if "paper" in only:
        paper_vs_exact(9.5 if args.quick else 8.5, 0.05, [1e-6] if args.quick else [1e-8, 1e-6, 1e-5])
    if "profile" in only:
        profile(8.5 if args.quick else 3.0)
    if "column" in only:
        column([0.4] if args.quick else [0.1, 0.4], 8.0 if args.quick else 3.0, 1 if args.quick else 3)
    if "diagram" in only:
        full_diagram(np.array([0.4]) if args.quick else np.round(np.arange(1, 17) * 0.05, 2),
                     8.0 if args.quick else 3.0)
    if "scaling" in only:
        scaling([10, 30] if args.quick else [10, 30, 100, 300], 2 if args.quick else 3)
    print(f"\ntotal {time.perf_counter() - t_all:.0f} s, load average at end: {os.getloadavg()}")


if __name__ == "__main__":
    main()
