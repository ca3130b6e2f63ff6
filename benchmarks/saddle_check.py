"""Do the paper's scheme and FIRE to 1e-6 γR stop on the saddle past the 2-2-0-B pitchfork (MW N = 12)?

For each k/γ the column's first pitchfork out of 2-2-0-B is located again
(:func:`ase_bubbles.protocol.boundaries.column_start`), its symmetric state compressed
affinely 0.005 and 0.02 D past it, projected on its symmetry group, with and without 1e-6 D of
noise, and relaxed by ASE's FIRE to fmax = 1e-6 γR and by the paper's scheme
(:func:`ase_bubbles.kernels.paper_scheme.relax_paper_scheme`, threshold 1e-6 γR); printed: the
iterations and the lowest eigenvalue of J at the end (γ/D; < 0: a saddle).  Usage:
``python benchmarks/saddle_check.py DIAGRAM.h5 [--k 0.3,0.1]`` with the sampled N = 12 diagram
(bifurcations located), e.g. the file ``benchmarks/boundaries.py --n 12 --diagram`` writes.
Units: lengths in D, k as k/γ.
"""

import argparse
import warnings

import numpy as np
from ase.optimize import FIRE

from _common import machine

from ase_bubbles.caps import cell_axis, set_cap_separation
from ase_bubbles.kernels.paper_scheme import relax_paper_scheme
from ase_bubbles.protocol.bifurcations import critical_eigenvalue
from ase_bubbles.protocol.boundaries import _system_of, column_start
from ase_bubbles.protocol.diagram import read_diagram
from ase_bubbles.protocol.symmetry import group_of
from ase_bubbles.units import FORCE_R_TO_D, RADIUS


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("diagram")
    parser.add_argument("--k", default="0.3,0.1")
    args = parser.parse_args()
    print(machine())
    warnings.simplefilter("ignore")
    diag = read_diagram(args.diagram)
    print("| k/γ | pitchfork L | start L | noise | FIRE steps | FIRE λ_min | paper iterations | paper λ_min |")
    print("|---:|---:|---:|---:|---:|---:|---:|---:|")
    for k in (float(v) for v in args.k.split(",")):
        column = next(c for c in diag.columns if abs(c.k - k) < 1e-9)
        data = column.data
        index = next(i for i, (kind, before) in enumerate(zip(data["bifurcation_kind"], data["bifurcation_from"]))
                     if kind == "pitchfork" and before == "2-2-0-B")
        atoms = _system_of(diag.attrs, k, float(data["bifurcation_length"][index]))
        event = column_start(atoms, column, index)
        axis, upper = cell_axis(atoms), event.bracket[0]
        group = group_of(event.upper, upper, axis)
        for past in (0.005, 0.02):
            length = upper - past
            x = event.upper.copy()
            x[:, 2] *= length / upper
            for noise in (0.0, 1e-6):
                start = group.positions(x, length, axis) + noise * np.random.default_rng(0).standard_normal(x.shape)
                set_cap_separation(atoms, length)
                atoms.positions = start
                fire = FIRE(atoms, logfile=None)
                fire.run(fmax=1e-6 * FORCE_R_TO_D, steps=20000)  # 1e-6 γR in γD
                fire_lambda = critical_eigenvalue(atoms)[0]
                paper = relax_paper_scheme(start / RADIUS, length / RADIUS, k, threshold=1e-6, max_iter=200000)
                atoms.positions = paper.centres * RADIUS
                print(f"| {k:g} | {event.length:.5f} | {length:.4f} | {noise:g} | {fire.nsteps} | {fire_lambda:.3e} | "
                      f"{paper.iterations} ({paper.status}) | {critical_eigenvalue(atoms)[0]:.3e} |")


if __name__ == "__main__":
    main()
