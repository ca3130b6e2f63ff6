"""The protocol layer: relaxation, stability, the continuation in L and everything built on it.

Above the kernels (:mod:`ase_bubbles.kernels`) and the ASE objects (calculators, trap, walls),
below the analysis and files (:mod:`ase_bubbles.structures`, :mod:`ase_bubbles.storage`) and the
command line:

* :mod:`~ase_bubbles.protocol.optimize` — :class:`~ase_bubbles.protocol.optimize.PseudoTransient`,
  the Newton optimiser;
* :mod:`~ase_bubbles.protocol.stability` — the force Jacobian and its lowest mode;
* :mod:`~ase_bubbles.protocol.relaxation` — one relaxation at one L: optimisers, fallbacks, the
  stability test, the relaxation flow;
* :mod:`~ase_bubbles.protocol.symmetry` and :mod:`~ase_bubbles.protocol.default_path` — the chain's
  symmetry groups and the rules that make the path independent of round-off;
* :mod:`~ase_bubbles.protocol.continuation` — one state after another along L;
* :mod:`~ase_bubbles.protocol.sweep`, :mod:`~ase_bubbles.protocol.transitions`,
  :mod:`~ase_bubbles.protocol.bifurcations`, :mod:`~ase_bubbles.protocol.branches` — the recorded
  sweep and what is located between its steps;
* :mod:`~ase_bubbles.protocol.settings` and :mod:`~ase_bubbles.protocol.diagram` — the options, and
  many sweeps in parallel, on the process pools of :mod:`~ase_bubbles.protocol.workers`.

The public names (``relax``, ``sweep``) are importable from :mod:`ase_bubbles`.
"""
