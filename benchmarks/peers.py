"""ase_bubbles against jax-md, side by side: the same soft-sphere sweep and diagram in one session.

    pip install ".[bench]"        # jax-md (JAX on the CPU)
    python benchmarks/peers.py [--quick] [--repeats R]

The system (identical in both): N = 10 soft spheres of diameter D, Hookean
overlaps, pair stiffness k_b = 1 (energy k_b δ²/2, δ = D − r: jax-md's own
``soft_sphere`` pair energy with σ = D, ε = k_b, α = 2), flat caps at z = 0 and
z = L with the wall spring k_w = k_b (the ``SoftSpheres`` default), the radial
trap k/k_b = 0.4 about the tube axis.  Units: lengths in D, forces in k_b·D,
energies in k_b·D².  Protocol: L = 10 → 3 in steps of ΔL = 0.01 (701
relaxations), each from the previous state compressed affinely in z (as
ase_bubbles' sweep predicts), relaxed to a largest force of 1e-6 k_b·D.

jax-md: ``jax_md.minimize.fire_descent`` with its default settings, the step
jit-compiled inside a ``lax.while_loop`` that runs to the force tolerance
(one compiled relaxation, L and k as traced arguments, so nothing is compiled
again between steps or columns), float64.  ase_bubbles: its ordinary
``sweep`` (default optimiser, stability test and classification of every
step included) and ``diagram`` (its process pool).  The diagram is the
16-column soft-sphere diagram k/k_b = 0.05:0.8:0.05, jax-md running the
same 16 sweeps one after the other.

"Whole" times include the import (measured in a fresh interpreter) and, for
jax-md, the compilation of the first relaxation; "warm" times exclude both
(jax-md: the same run again once compiled).  Each cell gives the wall-clock
time and, in brackets, the CPU time (all threads and worker processes: the
work done, which a shared machine inflates much less than the wall time), the
minimum of ``R`` repeats (the two diagrams alternate, each pair's ratio is printed
too, with the share of the machine's CPU time its hypervisor took meanwhile, the
"steal" of /proc/stat: on a shared virtual machine the wall times move with it); the
load average is printed.
Sanity: the same model (jax-md's energy at ase_bubbles' relaxed states, and
jax-md's FIRE started from them, which must stay put) and the path each
finds (ase_bubbles' classifier applied to both; FIRE has no stability test,
so it may stay on a branch that ase_bubbles leaves as a saddle).  Without jax-md installed the
script says so and stops.
"""

import importlib.util
import os
import resource
import subprocess
import sys
import time
import warnings

import numpy as np

from _common import machine

N, K, START, TO, STEP, FMAX = 10, 0.4, 10.0, 3.0, 0.01, 1e-6
DIAGRAM_KS = np.round(np.arange(1, 17) * 0.05, 10)
MAX_FIRE_STEPS = 200_000


def cpu_seconds():
    """CPU seconds used so far by this process, its threads and its finished child processes."""
    own, children = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


def import_seconds(statement, repeats):
    """(wall, CPU) seconds of ``statement`` (imports) in a fresh interpreter, min of ``repeats`` each."""
    code = ("import time; t, c = time.perf_counter(), time.process_time(); "
            f"{statement}; print(time.perf_counter() - t, time.process_time() - c)")
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    runs = [subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                           env=env).stdout.split()[-2:] for _ in range(repeats)]
    return Seconds(min(float(w) for w, _ in runs), min(float(c) for _, c in runs))


def start_system(k):
    """The ase_bubbles system both runs start from (its default straight chain, slightly perturbed)."""
    from ase_bubbles.system import make_system

    return make_system("soft", N, k, length=START)


def lengths():
    from ase_bubbles.protocol.sweep import sweep_lengths

    return sweep_lengths(START, TO, STEP)


# ---------------------------------------------------------------------------------------------- jax-md
def jax_md_relaxer():
    """A compiled ``relax(R, L, k, axis) -> (R, fire steps, largest force)``, FIRE from jax-md."""
    import jax
    import jax.numpy as jnp
    from jax import lax
    from jax_md import energy, minimize, space

    jax.config.update("jax_enable_x64", True)
    displacement, shift = space.free()
    pairs = energy.soft_sphere_pair(displacement, sigma=1.0, epsilon=1.0, alpha=2.0)  # k_b δ²/2

    def total_energy(R, L, k, axis):
        z = R[:, 2]
        caps = 0.5 * (jnp.maximum(0.5 - z, 0.0) ** 2 + jnp.maximum(z + 0.5 - L, 0.0) ** 2)  # k_w = k_b
        trap = 0.5 * k * jnp.sum((R[:, :2] - axis) ** 2)
        return pairs(R) + jnp.sum(caps) + trap

    init, apply = minimize.fire_descent(total_energy, shift)

    def largest(force):
        return jnp.sqrt(jnp.max(jnp.sum(force ** 2, axis=1)))

    @jax.jit
    def relax(R, L, k, axis):
        state = init(R, L=L, k=k, axis=axis)

        def more(carry):
            st, i = carry
            return (largest(st.force) > FMAX) & (i < MAX_FIRE_STEPS)

        def step(carry):
            st, i = carry
            return apply(st, L=L, k=k, axis=axis), i + 1

        state, steps = lax.while_loop(more, step, (state, 0))
        return state.position, steps, largest(state.force)

    return relax, jax.jit(total_energy)


def jax_md_sweep(relax, energy_fn, k):
    """One compression sweep with jax-md: positions, energies, FIRE steps and forces per step."""
    import jax.numpy as jnp

    atoms = start_system(k)
    axis = jnp.asarray(atoms.cell.diagonal()[:2] / 2)
    R, previous = jnp.asarray(atoms.positions), START
    out = {"positions": [], "energy": [], "steps": [], "fmax": []}
    for L in lengths():
        R = R.at[:, 2].multiply(L / previous)  # affine predictor, as the ase_bubbles sweep
        R, steps, fmax = relax(R, L, k, axis)
        out["positions"].append(np.asarray(R))
        out["energy"].append(float(energy_fn(R, L, k, axis)))
        out["steps"].append(int(steps))
        out["fmax"].append(float(fmax))
        previous = L
    return {key: np.asarray(value) for key, value in out.items()}


# ------------------------------------------------------------------------------------------ ase_bubbles
def ase_bubbles_sweep(k):
    from ase_bubbles.protocol.sweep import sweep

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return sweep(start_system(k), to=TO, step=STEP, fmax=FMAX)


def ase_bubbles_diagram():
    from ase_bubbles.protocol.diagram import diagram

    return diagram("soft", N, DIAGRAM_KS, to=TO, step=STEP, start=START, fmax=FMAX)


def first_of_runs(labels, length):
    """(label, L) where each run of equal consecutive labels starts."""
    return [(lab, length[i]) for i, lab in enumerate(labels) if i == 0 or lab != labels[i - 1]]


def structures(positions, length):
    from ase_bubbles.structures import classify

    return [classify(x, L).label for x, L in zip(positions, length)]


# ----------------------------------------------------------------------------------------------- report
class Seconds:
    """Wall and CPU seconds of one piece of work (CPU: all threads and child processes)."""

    def __init__(self, wall, cpu):
        self.wall, self.cpu = wall, cpu

    def __add__(self, other):
        return Seconds(self.wall + other.wall, self.cpu + other.cpu)

    def __sub__(self, other):
        return Seconds(self.wall - other.wall, self.cpu - other.cpu)

    def cell(self, digits=2):
        return f"{self.wall:.{digits}f} s ({self.cpu:.{digits}f} s)"


def ratio(a, b):
    """The cell of a / b, wall (CPU)."""
    return f"{a.wall / b.wall:.2f} ({a.cpu / b.cpu:.2f})"


def timed(fn, repeats):
    """(min wall and min CPU seconds, last result) over ``repeats`` calls."""
    wall, cpu, result = float("inf"), float("inf"), None
    for _ in range(repeats):
        start, start_cpu = time.perf_counter(), cpu_seconds()
        result = fn()
        wall, cpu = min(wall, time.perf_counter() - start), min(cpu, cpu_seconds() - start_cpu)
    return Seconds(wall, cpu), result


def cpu_jiffies():
    """(steal, total) CPU ticks of the whole machine so far (/proc/stat), or None off Linux."""
    try:
        with open("/proc/stat") as f:
            ticks = [int(x) for x in f.readline().split()[1:]]
    except (OSError, ValueError):
        return None
    return ticks[7] if len(ticks) > 7 else 0, sum(ticks[:8])


def measured(fn):
    """(Seconds, steal %) of one call: the share of the machine's CPU time the hypervisor took meanwhile
    (a virtual machine's noisy neighbours; NaN where /proc/stat is missing)."""
    before, start, start_cpu = cpu_jiffies(), time.perf_counter(), cpu_seconds()
    fn()
    seconds, after = Seconds(time.perf_counter() - start, cpu_seconds() - start_cpu), cpu_jiffies()
    if before is None or after is None or after[1] == before[1]:
        return seconds, float("nan")
    return seconds, 100.0 * (after[0] - before[0]) / (after[1] - before[1])


def fastest(runs):
    """The least wall and the least CPU time of several :class:`Seconds`."""
    return Seconds(min(r.wall for r in runs), min(r.cpu for r in runs))


def load():
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


def kernels():
    """The CPU family, numpy's SIMD dispatch (baseline + the extensions found) and the BLAS kernels in use:
    what two machines' runs differ in below the Python level (docs/performance.md, why this machine is
    slower)."""
    family = ""
    try:
        with open("/proc/cpuinfo") as f:
            family = next(("family " + line.split(":", 1)[1].strip() for line in f if line.startswith("cpu family")), "")
    except OSError:
        pass
    try:
        from numpy._core._multiarray_umath import __cpu_baseline__, __cpu_dispatch__, __cpu_features__

        simd = "+".join(list(__cpu_baseline__) + [f for f in __cpu_dispatch__ if __cpu_features__.get(f)])
    except ImportError:
        simd = "unknown"
    from threadpoolctl import threadpool_info

    blas = ", ".join(f"{i['internal_api']} {i.get('architecture', '')}".strip() for i in threadpool_info()
                     if i.get("user_api") == "blas")
    return f"CPU {family or 'family unknown'}; numpy SIMD {simd}; BLAS {blas or 'none found'}"


def main(quick, repeats):
    print(machine())
    print(kernels())
    if importlib.util.find_spec("jax_md") is None:
        print("jax-md is not installed: nothing to compare (pip install '.[bench]' installs it).")
        return
    import jax

    print(f"jax {jax.__version__} on {jax.devices()[0].platform}; load average before: {load()}")
    imp_ours = import_seconds("import ase_bubbles.protocol.sweep, ase_bubbles.protocol.diagram", repeats)
    imp_jax = import_seconds("import jax, jax_md", repeats)

    relax, energy_fn = jax_md_relaxer()
    jax_first, _ = timed(lambda: jax_md_sweep(relax, energy_fn, K), 1)  # includes the compilation
    jax_warm, jax_run = timed(lambda: jax_md_sweep(relax, energy_fn, K), repeats)
    ours, run = timed(lambda: ase_bubbles_sweep(K), repeats)
    compile_s = jax_first - jax_warm

    print()
    print(f"One sweep, N = {N}, k/k_b = {K}, L = {START:g} -> {TO:g}, ΔL = {STEP}, fmax = {FMAX:g} "
          f"({len(run.length)} relaxations), min of {repeats}, load after: {load()}")
    print()
    print("| wall time (CPU time) | ase_bubbles | jax-md (FIRE, jit + while_loop) | jax-md / ase_bubbles |")
    print("|---|---:|---:|---:|")
    print(f"| import | {imp_ours.cell()} | {imp_jax.cell()} | |")
    print(f"| compile (first relaxation) | – | {compile_s.cell()} | |")
    print(f"| sweep, warm | {ours.cell()} | {jax_warm.cell()} | {ratio(jax_warm, ours)} |")
    whole_ours, whole_jax = imp_ours + ours, imp_jax + jax_first
    print(f"| whole (import + compile + sweep) | {whole_ours.cell()} | {whole_jax.cell()} "
          f"| {ratio(whole_jax, whole_ours)} |")
    print(f"| optimiser steps | {int(run.optimizer_steps.sum())} | {int(jax_run['steps'].sum())} (FIRE) | |")

    # sanity 1, the same model: jax-md's energy at ase_bubbles' relaxed states, and its FIRE started there
    import jax.numpy as jnp

    axis = jnp.asarray(start_system(K).cell.diagonal()[:2] / 2)
    e_jax = np.array([float(energy_fn(jnp.asarray(x), L, K, axis)) for x, L in zip(run.positions, run.length)])
    held = [relax(jnp.asarray(x), L, K, axis) for x, L in zip(run.positions, run.length)]
    moved = max(float(np.abs(np.asarray(r) - x).max()) for (r, _, _), x in zip(held, run.positions))
    # sanity 2, the same path: structures along the two sweeps (ase_bubbles' classifier on both)
    labels = structures(jax_run["positions"], run.length)
    same = np.mean(np.array(labels) == run.structure)
    print()
    print(f"Sanity, same model: jax-md's energy at ase_bubbles' {len(run.length)} states differs by at most "
          f"{np.abs(e_jax - run.energy).max():.1e} k_b·D²; jax-md FIRE started from each moves it by at most "
          f"{moved:.1e} D (all ase_bubbles steps converged: {bool(run.converged.all())}).")
    print(f"Sanity, same path: same structure at {100 * same:.1f} % of the steps; largest energy difference "
          f"{np.abs(run.energy - jax_run['energy']).max():.2e} k_b·D²; jax-md largest final force "
          f"{jax_run['fmax'].max():.1e} k_b·D, relaxations at the step limit: "
          f"{int((jax_run['steps'] >= MAX_FIRE_STEPS).sum())}.")
    for name, labs in (("ase_bubbles", list(run.structure)), ("jax-md", labels)):
        print(f"  {name:11s} " + ", ".join(f"{lab} from L = {L:.2f}" for lab, L in first_of_runs(labs, run.length)))
    if quick:
        return

    # the diagrams alternate, so that both see the machine's slow and fast phases alike
    pairs = [(measured(lambda: [jax_md_sweep(relax, energy_fn, k) for k in DIAGRAM_KS]), measured(ase_bubbles_diagram))
             for _ in range(repeats)]
    jax_cols, ours_diag = fastest([j[0] for j, _ in pairs]), fastest([o[0] for _, o in pairs])
    print()
    print(f"Diagram, {len(DIAGRAM_KS)} columns k/k_b = 0.05:0.8:0.05, same sweeps, the two alternating, min of "
          f"{repeats}, load after: {load()}")
    print()
    print("| wall time (CPU time) | ase_bubbles (diagram, process pool) | jax-md (16 sweeps, compiled once) "
          "| jax-md / ase_bubbles |")
    print("|---|---:|---:|---:|")
    print(f"| warm (ase_bubbles: its workers' imports included) | {ours_diag.cell(1)} | {jax_cols.cell(1)} "
          f"| {ratio(jax_cols, ours_diag)} |")
    whole_ours, whole_jax = imp_ours + ours_diag, imp_jax + compile_s + jax_cols
    print(f"| whole (import + compile) | {whole_ours.cell(1)} | {whole_jax.cell(1)} | {ratio(whole_jax, whole_ours)} |")
    print()
    print("Each pair, whole: jax-md / ase_bubbles, wall (CPU) [host steal during jax-md, ase_bubbles]: " + "; ".join(
        f"{ratio(imp_jax + compile_s + j, imp_ours + o)} [{js:.0f} %, {os_:.0f} %]" for (j, js), (o, os_) in pairs))

if __name__ == "__main__":
    main("--quick" in sys.argv, int(sys.argv[sys.argv.index("--repeats") + 1]) if "--repeats" in sys.argv else 3)
