"""Regenerate the stored reference trajectory of tests/test_regression.py.

    python tests/data/regenerate.py

Run it only after a change that is meant to alter the Morse-Witten results, and say why in the
commit.  The frames are a short sweep: N = 6 Morse-Witten bubbles, k/γ = 0.4, L = 6 -> 4.4 D
in steps of 0.1 D, LBFGS, fmax 1e-9 γD, seed 0.
"""

import os
import sys

REFERENCE = os.path.join(os.path.dirname(os.path.abspath(__file__)), "mw_n6_k0.4.traj")
SETTINGS = {"n": 6, "k": 0.4, "to": 4.4, "step": 0.1, "fmax": 1e-9, "optimizer": "lbfgs", "seed": 0}


def run(traj=None):
    from ase_bubbles.protocol.sweep import sweep
    from ase_bubbles.system import make_system

    s = SETTINGS
    atoms = make_system("mw", s["n"], s["k"], seed=s["seed"])
    return sweep(atoms, to=s["to"], step=s["step"], fmax=s["fmax"], optimizer=s["optimizer"], traj=traj)


if __name__ == "__main__":
    run(traj=REFERENCE)
    print(f"wrote {REFERENCE}", file=sys.stderr)
