"""Command line: ``ase-bubbles sweep | demo | diagram | run | plot | export | view | lab | gui-config``.

Units: lengths (``--from``, ``--to``, ``--step``) in bubble diameters D; ``--k``
is the dimensionless trap ratio k/k_b (soft spheres) or k/γ (Morse–Witten);
``--fmax`` in k_b·D or γD.  The trap can instead be given in laboratory units
(``--rpm`` with densities, diameter and surface tension or stiffness;
:mod:`ase_bubbles.lab`).  Warnings print as one line each.

Exit status (:data:`EXIT_CODES`): 0 done; 1 done, but some steps did not
converge (flagged in the files); 2 refused before any work (bad input, an
output that exists without ``--overwrite``, clashing or unwritable outputs) or
stopped at a model limit (the partial file kept, ``complete = False``); 3 a
diagram with failed columns (stored with their reason; run it again to retry
them); 4 an output could not be written (a full disk, a file size limit: the
message names the file, the cause and what the files on disk hold); 130
interrupted (Ctrl-C); 143 a diagram terminated by SIGTERM (the finished
columns saved).
"""

import argparse
import os
import sys
import time
import warnings
from importlib import resources

import numpy as np

from . import __version__
from .calculators import MODEL_CLASSES
from .protocol.branches import BRANCH_DEFAULTS
from .protocol.settings import DEFAULT_FMAX, DEFAULT_OPTIMIZER, DEFAULT_STABILITY_TOL, OPTIMIZER_CHOICES
from .validation import check_outputs, check_seed, make_folder

#: Exit status of ``ase-bubbles`` (see the module doc).
EXIT_CODES = {0: "done", 1: "done, some steps did not converge", 2: "refused (bad input) or stopped at a model limit",
              3: "diagram: some columns failed", 4: "an output could not be written (full disk, file size limit)",
              130: "interrupted", 143: "diagram: terminated (SIGTERM)"}


class _HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """Every default in ``--help``, except where there is none to show (None, flags, required) or
    the help text already says it."""

    def _get_help_string(self, action):
        text = action.help or ""
        if ("default" in text or action.required or not action.option_strings
                or any(action.default is nothing for nothing in (None, False, argparse.SUPPRESS))):
            return text
        return text + " (default: %(default)s)"


class _Parser(argparse.ArgumentParser):
    """Bad arguments: one line on stderr and exit status 2; defaults shown in --help."""

    def __init__(self, *args, **kwargs):
        kwargs.setdefault("formatter_class", _HelpFormatter)
        super().__init__(*args, **kwargs)

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message}\n")


#: The main job: the source paper's Table 1 run (Morse-Witten, N = 10, k/γ = 0.4, L 10 -> 3,
#: ΔL = 0.05 D, the paper's "not more than five percent of a bubble diameter").
DEMO = {"model": "mw", "n": 10, "k": 0.4, "start": None, "to": 3.0, "step": 0.05}
#: Default bracket (D) of the located transitions: ±0.001 D, below the MW model's own error (docs/accuracy_cost.md).
DEFAULT_TRANSITION_TOL = 0.002


def _positive(text):
    value = float(text)
    if not np.isfinite(value) or value <= 0:
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text}")
    return value


def _nonnegative(text):
    value = float(text)
    if not np.isfinite(value) or value < 0:
        raise argparse.ArgumentTypeError(f"must be a finite number >= 0, got {text}")
    return value


def _seed(text):
    try:
        return check_seed("seed", int(text))
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer in [0, 2**32), got {text}") from None


def _add_overwrite_option(p):
    p.add_argument("--overwrite", action="store_true",
                   help="replace existing output files (kept otherwise; replaced only by a finished run)")


def _count(text):
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be an integer >= 1, got {text}")
    return value


#: Bracket (D) of the located bifurcations (``--bifurcations``): root finding on the lowest eigenvalue.
DEFAULT_BIFURCATION_TOL = 1e-6


def _count_or_zero(text):
    value = int(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be an integer >= 0, got {text}")
    return value


def _add_bifurcation_option(p):
    p.add_argument("--bifurcations", action="store_true",
                   help="locate every loss of stability to 1e-6 D by root finding on the lowest eigenvalue "
                        "and classify it (pitchfork, fold, complex pair, crossing)")


def _add_branch_options(p):
    p.add_argument("--branches", action="store_true",
                   help="follow every stable branch from the bifurcations (implies --bifurcations); "
                        "stored as the HDF5 group 'branches'")
    p.add_argument("--branch-depth", type=_count_or_zero, default=None,
                   help=f"generations of branches, with --branches (default {BRANCH_DEFAULTS['depth']})")
    p.add_argument("--branch-width", type=_count, default=None,
                   help=f"branches followed from one parent at most, with --branches (default {BRANCH_DEFAULTS['width']})")


def _branch_settings(parser, args):
    """Refuse --branch-depth/--branch-width without --branches (they would be ignored); fill in their defaults."""
    if not hasattr(args, "branches"):
        return
    given = [name for name in ("depth", "width") if getattr(args, f"branch_{name}") is not None]
    if given and not args.branches:
        parser.error(f"{', '.join(f'--branch-{name}' for name in given)} needs --branches (the branch tree is "
                     "followed only with it)")
    for name, value in BRANCH_DEFAULTS.items():
        if getattr(args, f"branch_{name}") is None:
            setattr(args, f"branch_{name}", value)


def _add_optimizer_option(p):
    p.add_argument("--optimizer", choices=OPTIMIZER_CHOICES, default=DEFAULT_OPTIMIZER,
                   help="ASE optimiser (default auto: trust for soft spheres up to N = 50, newton elsewhere, sparse at any N; fire only for a large N without an analytic Jacobian)")


def _add_stability_option(p):
    p.add_argument("--stability-tol", type=_nonnegative, default=DEFAULT_STABILITY_TOL,
                   help="relative stability tolerance: a state is a saddle if its lowest eigenvalue is below "
                        "-tol times the largest diagonal element of the force Jacobian (default %(default)g)")


def _settings(args, transition_tol, bifurcation_tol=None):
    """The :class:`~ase_bubbles.protocol.settings.SweepSettings` of the parsed options (checked there)."""
    from .protocol.settings import SweepSettings

    return SweepSettings(fmax=args.fmax, optimizer=args.optimizer, stability_tol=args.stability_tol,
                         transition_tol=transition_tol, min_step=args.min_step, bifurcation_tol=bifurcation_tol)


def _add_sweep_options(p, required):
    p.add_argument("--model", choices=sorted(MODEL_CLASSES), default=DEMO["model"],
                   help="soft: soft spheres (Durian's bubble model); mw: Morse-Witten bubbles")
    p.add_argument("--n", type=_count, required=required, default=DEMO["n"], help="number of bubbles N")
    p.add_argument("--k", type=_nonnegative, default=None,
                   help="trap strength as the ratio k/k_b (soft) or k/gamma (mw)"
                        + ("; or give the experiment with --rpm" if required else f" (default {DEMO['k']:g}, "
                                                                                  "unless --rpm)"))
    p.add_argument("--vary", choices=("L", "k"), default="L",
                   help="the control parameter: L, the cap separation at fixed --k (compression, expansion), or k, "
                        "the trap ratio at fixed --length (spin-up, spin-down: --from, --to, --step and the brackets "
                        "are then trap ratios); default %(default)s")
    p.add_argument("--length", type=_positive, default=None,
                   help="with --vary k: the fixed cap separation L/D; the chain is first compressed at k = --from "
                        "from L = N to it in steps of 0.05 D (not recorded, --min-step not used)")
    p.add_argument("--from", dest="start", type=_positive, default=None,
                   help="first cap separation L/D (default N: just touching); with --vary k the first trap ratio "
                        "(default --k)")
    p.add_argument("--to", type=_positive, required=required, default=DEMO["to"],
                   help="last cap separation L/D; with --vary k the last trap ratio")
    p.add_argument("--step", type=_positive, required=required, default=DEMO["step"],
                   help="|Delta L| per recorded step, in D; with --vary k |Delta k|")
    p.add_argument("--fmax", type=_positive, default=DEFAULT_FMAX,
                   help="force tolerance of each relaxation, in k_b*D or gamma*D (default %(default)g)")
    _add_optimizer_option(p)
    _add_stability_option(p)
    p.add_argument("--seed", type=_seed, default=0, help="seed of the symmetry-breaking perturbation")
    _add_model_options(p)
    _add_lab_options(p)
    p.add_argument("--min-step", type=_positive, default=None,
                   help="adaptive stepping: --step is the largest step, halved down to this (D) where the "
                        "structure or the contacts change")
    p.add_argument("--transition-tol", type=_positive, default=None,
                   help="locate each change of structure to this bracket, in D (default 0.002, or --step "
                        "if smaller)")
    p.add_argument("--no-transitions", action="store_true", help="do not locate the changes of structure")
    _add_bifurcation_option(p)
    _add_branch_options(p)
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def _add_model_options(p):
    """--law (soft spheres) and --forces (Morse-Witten); each refused with the other model."""
    p.add_argument("--law", choices=("hooke", "hertz"), default=None,
                   help="soft-sphere overlap law (default hooke; soft spheres only)")
    p.add_argument("--forces", choices=("contact", "gradient"), default=None,
                   help="Morse-Witten forces: the paper's contact-force sum, or the exact gradient of the "
                        "stored energy (default contact; mw only; docs/theory.md, Two force definitions)")


def _add_lab_options(p, rpm_help="trap from the experiment instead of --k: rotation rate of the tube, rpm"):
    g = p.add_argument_group("the trap in laboratory units (ase_bubbles.lab, docs/units.md)")
    g.add_argument("--rpm", type=_nonnegative, default=None, help=rpm_help)
    g.add_argument("--liquid-density", type=_positive, default=0.998, help="liquid density, g/cm^3 (water)")
    g.add_argument("--density", type=_nonnegative, default=None, help="bubble or bead density, g/cm^3")
    size = g.add_mutually_exclusive_group()
    size.add_argument("--diameter", type=_positive, default=None, help="bubble or bead diameter, mm")
    size.add_argument("--volume", type=_positive, default=None, help="bubble volume, mm^3")
    g.add_argument("--surface-tension", type=_positive, default=None,
                   help="surface tension, mN/m (mw; for soft it sets k_b = gamma/2)")
    g.add_argument("--stiffness", type=_positive, default=None, help="soft-sphere pair stiffness k_b, N/m")


#: The options of the :mod:`ase_bubbles.lab` inputs, by parameter name: how its messages name them here.
LAB_OPTIONS = {"rpm": "--rpm", "liquid_density": "--liquid-density", "particle_density": "--density",
               "diameter": "--diameter", "volume": "--volume", "surface_tension": "--surface-tension",
               "stiffness": "--stiffness", "length": "--length", "ratio": "--ratio"}


def _lab_inputs(args):
    """The keyword arguments of :func:`ase_bubbles.lab.trap_ratio` given on the command line (and ``names``)."""
    if args.density is None or (args.diameter is None and args.volume is None):
        raise ValueError("the experiment needs --density (g/cm^3) and --diameter (mm) or --volume (mm^3)")
    return dict(liquid_density=args.liquid_density, particle_density=args.density, diameter=args.diameter,
                volume=args.volume, surface_tension=args.surface_tension, stiffness=args.stiffness,
                names=LAB_OPTIONS)


def _trap_ratio(args, default=None):
    """k/γ or k/k_b from --k or from --rpm and the experiment's numbers; ValueError if neither or both."""
    if args.rpm is None:
        if args.k is None and default is None:
            raise ValueError("give the trap: --k (k/k_b or k/gamma) or --rpm with the experiment's numbers")
        lab_only = [name for name in ("density", "diameter", "volume", "surface_tension", "stiffness")
                    if getattr(args, name) is not None]
        if lab_only:
            raise ValueError(f"--{lab_only[0].replace('_', '-')} is an input of --rpm: give --rpm too, or drop it")
        return default if args.k is None else args.k
    if args.k is not None:
        raise ValueError("give --k or --rpm, not both")
    from .lab import trap_ratio

    return trap_ratio(args.model, args.rpm, **_lab_inputs(args))


def _calculator_parameters(args):
    """Calculator parameters from --law (soft only) and --forces (mw only), refused for the other model."""
    if args.model == "mw":
        if args.law is not None:
            raise ValueError("--law is a soft-sphere option: Morse-Witten bubbles have their own law (drop --law "
                             "or use --model soft)")
        return {} if args.forces is None else {"forces": args.forces}
    if args.forces is not None:
        raise ValueError("--forces is a Morse-Witten option (--model mw)")
    return {} if args.law is None else {"law": args.law}


def build_parser():
    """The ``ase-bubbles`` argument parser: one subcommand per job (module doc); bad arguments exit 2."""
    parser = _Parser(
        prog="ase-bubbles",
        description="Compress a line of bubbles or soft spheres held on the axis of a spinning tube "
                    "(harmonic radial trap) between two flat caps, and record every relaxed step. "
                    "Lengths in bubble diameters D; trap strength as k/k_b or k/gamma.",
        epilog="exit status: " + "; ".join(f"{code} {meaning}" for code, meaning in EXIT_CODES.items()),
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    p = sub.add_parser("sweep", help="one compression (or expansion) sweep",
                       description="Relax a chain at each cap separation from --from to --to and write an "
                                   "HDF5 file (and optionally an ASE trajectory and a plot).")
    _add_sweep_options(p, required=True)
    p.add_argument("--out", required=True, help="HDF5 output file")
    p.add_argument("--traj", help="ASE trajectory output (open with ase gui)")
    p.add_argument("--plot", help="PNG of cap force, structure and contacts vs L; with --branches the "
                                  "bifurcation diagram of the tree")
    _add_overwrite_option(p)

    p = sub.add_parser("demo", help="the main job on defaults: N=10 Morse-Witten bubbles, k/gamma=0.4, L 10 -> 3",
                       description="Run the default sweep and write OUTDIR/demo.h5, demo.traj and demo.png "
                                   "(replacing those of an earlier demo once the new run has finished).")
    _add_sweep_options(p, required=False)
    p.add_argument("--outdir", default="out", help="output folder")

    p = sub.add_parser("diagram", help="stability diagram: one sweep per trap strength, in parallel, resumable",
                       description="Compress a chain from straight for each trap ratio, label every step, "
                                   "locate the transitions and write them to an HDF5 file column by column "
                                   "(a killed run started again skips the finished columns).")
    p.add_argument("--model", choices=sorted(MODEL_CLASSES), default="mw",
                   help="soft: soft spheres; mw: Morse-Witten bubbles")
    p.add_argument("--n", type=_count, required=True, help="number of bubbles N")
    p.add_argument("--k", required=True, help="trap ratios k/gamma (mw) or k/k_b (soft): 'start:stop:step' "
                                              "(stop included) or 'a,b,c'")
    p.add_argument("--from", dest="start", type=_positive, default=None, help="first L/D (default N)")
    p.add_argument("--to", type=_positive, required=True, help="last L/D")
    p.add_argument("--step", type=_positive, required=True, help="|Delta L| per recorded step, in D")
    p.add_argument("--transition-tol", type=_positive, default=None,
                   help="locate each change of structure to this bracket, in D (default 0.002, or --step "
                        "if smaller)")
    p.add_argument("--fmax", type=_positive, default=DEFAULT_FMAX, help="force tolerance (default %(default)g)")
    _add_optimizer_option(p)
    _add_stability_option(p)
    p.add_argument("--min-step", type=_positive, default=None,
                   help="adaptive stepping: --step is the largest step, halved down to this (D)")
    _add_bifurcation_option(p)
    _add_branch_options(p)
    p.add_argument("--cycle", action="store_true",
                   help="decompress each column from its most compressed state back to --from (hysteresis)")
    p.add_argument("--boundaries", action="store_true",
                   help="continue every fold and pitchfork of the columns in (L, k) as a curve (needs "
                        "--bifurcations); stored in --out as the group 'boundaries' (boundary_* datasets) and "
                        "drawn over --plot")
    p.add_argument("--boundaries-csv", default=None, help="with --boundaries: also write the curves' points as CSV")
    p.add_argument("--rows", default=None,
                   help="cap separations L/D of rows, 'start:stop:step' or 'a,b,c': at each a sweep in k at fixed L "
                        "over the range of --k (the chain compressed at the smallest k, then spun up; see "
                        "--row-spin), stored in --out as rows/L=<L>; the labels where rows and columns share a grid "
                        "point are compared")
    p.add_argument("--row-step", type=_positive, default=None,
                   help="|Delta k| of the rows (default: the spacing of --k)")
    p.add_argument("--row-spin", choices=("up", "down"), default="up",
                   help="rows compressed at the smallest k and spun up, or at the largest and spun down; default "
                        "%(default)s")
    p.add_argument("--workers", type=_count, default=None, help="parallel processes (default: the CPU count)")
    p.add_argument("--seed", type=_seed, default=0, help="seed of the symmetry-breaking perturbation")
    _add_model_options(p)
    p.add_argument("--out", required=True, help="HDF5 output file (resumed if it holds this diagram)")
    p.add_argument("--plot", help="PNG of the diagram (the paper's Figure 3 style)")
    _add_overwrite_option(p)
    p.add_argument("--no-progress", action="store_true", help="no progress bar")

    p = sub.add_parser("run", help="run a scene file (TOML): bubbles, walls, trap, gravity, pins, protocol",
                       description="Build the scene described by a TOML file (see docs/scenes.md), run its "
                                   "protocol (relax, compress, expand or cycle) and write the outputs it names.")
    p.add_argument("scene", help="scene TOML file")
    p.add_argument("--outdir", default=None, help="folder for the scene's relative output paths (default: .)")
    _add_overwrite_option(p)
    p.add_argument("--no-progress", action="store_true", help="no progress bar")

    p = sub.add_parser("plot", help="plot a sweep, scene or diagram HDF5 file (the kind is detected)",
                       description="Picture of an ase_bubbles HDF5 file: a sweep (cap force, structure, "
                                   "contacts vs L), a sweep --branches tree (its bifurcation diagram), a scene's single relaxed state (side views) or a diagram "
                                   "(structure over L/D and k). Any other file is named and refused (exit 2).")
    p.add_argument("file", help="sweep, scene or diagram HDF5 file")
    p.add_argument("--out", required=True, help="image output (PNG; the format follows the extension)")
    _add_overwrite_option(p)

    p = sub.add_parser("export", help="write a sweep HDF5 file for other viewers (OVITO ...)",
                       description="Write every recorded state of a sweep HDF5 file as extended XYZ: per "
                                   "particle 'radius' (D, what OVITO draws) and 'contacts'; per frame L, "
                                   "structure, cap forces (bottom, top), energy and the trap.")
    p.add_argument("file", help="sweep HDF5 file")
    p.add_argument("--format", choices=("extxyz",), default="extxyz", help="output format")
    p.add_argument("--out", default=None, help="output file (default: FILE with the format's extension)")
    _add_overwrite_option(p)

    p = sub.add_parser("view", help="open a trajectory or sweep file in ase gui, side-on, bubbles at true size",
                       description="Run ase gui on FILE (.traj, a sweep .h5, any file ASE reads) with the "
                                   "package's config, looking across the tube so the chain is seen side-on. "
                                   "ase gui labels lengths in Angstrom and energies in eV: read them as D "
                                   "and as the model's energy unit.")
    p.add_argument("file", help="file to view")
    p.add_argument("--rotations", default=None,
                   help="ase gui --rotations: comma-separated angles in degrees with their axis, e.g. 90y or "
                        "--rotations=-90x,30z (default 90y: the tube axis z from left to right)")
    p.add_argument("--dry-run", action="store_true", help="print the ase gui command instead of running it")

    p = sub.add_parser("lab", help="convert experiment units (rpm, g/cm^3, mm, mN/m) to k/gamma or k/k_b",
                       description="Trap ratio of a spinning tube, k = (rho_liquid - rho_particle) V omega^2, "
                                   "divided by gamma (mw) or k_b (soft); with --ratio the rpm that gives a "
                                   "ratio; with --length the cap separation in D (docs/units.md).")
    p.add_argument("--model", choices=sorted(MODEL_CLASSES), default="mw", help="mw: bubbles (k/gamma); soft: k/k_b")
    _add_lab_options(p, rpm_help="rotation rate of the tube, rpm")
    p.add_argument("--ratio", type=_nonnegative, default=None, help="instead of --rpm: the k/gamma or k/k_b wanted")
    p.add_argument("--length", type=_positive, default=None, help="cap separation in mm, printed as L/D")

    sub.add_parser("gui-config", help="print the path of the ase gui config that draws bubbles at true size")
    return parser


def summary_table(data, vary="L", max_rows=30):
    """Text table of the steps where the structure label changes (lengths in D; ``vary`` 'k': against k)."""
    labels = list(data["structure"])
    rows = [0] + [s for s in range(1, len(labels)) if labels[s] != labels[s - 1]]
    if len(rows) > max_rows:
        rows = rows[:: int(np.ceil(len(rows) / max_rows))]
    contacts = data["contacts"]
    x = data["length"] if vary == "L" else data["k"]
    lines = [f"{'L/D' if vary == 'L' else 'k':>8} {'structure':<15} {'cap force':>11} {'contacts mean/max':>18} {'max r':>8} {'converged':>9}"]
    for s in rows:
        lines.append(f"{x[s]:8.3f} {labels[s]:<15} {data['cap_force'][s].mean():11.4g} "
                     f"{contacts[s].mean():11.2f} / {contacts[s].max():<4d} {data['max_radial'][s]:8.4f} "
                     f"{str(bool(data['converged'][s])):>9}")
    return "\n".join(lines)


def transitions_text(data):
    """'L: before -> after' items of the located transitions of a sweep's ``data`` (lengths in D; k for a sweep in k)."""
    lengths = data.get("transition_length", data.get("transition_k", ()))
    reproduced = data.get("transition_reproduced", np.ones(len(lengths), dtype=bool))
    items = [f"{x:.3f}: {a} -> {b}" + ("" if ok else " (not reproduced from the upper state: a branch choice)")
             for x, a, b, ok in zip(lengths, data.get("transition_from", ()), data.get("transition_to", ()),
                                    reproduced)]
    return "; ".join(items) if items else "(none)"


def bifurcations_text(data, prefix=""):
    """'L: kind (before -> after)' items of the located bifurcations of a sweep's ``data`` (lengths in D; k for
    a sweep in k)."""
    items = [f"{x:.6f}: {kind} ({a} -> {b})" for x, kind, a, b in
             zip(data.get(prefix + "bifurcation_length", data.get(prefix + "bifurcation_k", ())), data.get(prefix + "bifurcation_kind", ()),
                 data.get(prefix + "bifurcation_from", ()), data.get(prefix + "bifurcation_to", ()))]
    return "; ".join(items) if items else "(none)"


def branches_text(tree):
    """One line per branch of :func:`ase_bubbles.protocol.branches.follow_branches`: origin, lengths, structures."""
    lines = [f"{len(tree) - 1} branches besides the main path"]
    for branch in tree[1:]:
        parent = tree[branch.parent].data
        labels = list(branch.data["structure"])
        sequence = [lab for i, lab in enumerate(labels) if i == 0 or lab != labels[i - 1]]
        joined = (f", joins branch {branch.joined_into} at {branch.joined_at:.3f}" if branch.joined_into >= 0 else "")
        if branch.bifurcation < 0:  # a state the default path set aside (Branch: bifurcation -1, side 0)
            origin = f"set aside by branch {branch.parent}'s default path at L = {branch.start_length:.6f}"
        else:
            origin = (f"from branch {branch.parent}'s {parent['bifurcation_kind'][branch.bifurcation]} at "
                      f"{parent['bifurcation_length'][branch.bifurcation]:.6f} "
                      f"({'+' if branch.side > 0 else '-'}mode)")
        lines.append(f"  branch {branch.index}: {origin}, "
                     f"L {branch.data['length'][0]:.3f} -> {branch.data['length'][-1]:.3f}: "
                     + " -> ".join(sequence) + joined)
    return "\n".join(lines)


def _model_limit(exc, args, files):
    """One line for a sweep stopped where the model fails: the cause, the parameter, the partial file."""
    partial = exc.partial
    steps = 0 if partial is None else len(partial.data["length"])
    cause = str(exc.__cause__ or exc)
    where = (f"--from {args.start if args.start is not None else args.n:g} is a start the model cannot hold for "
             f"--n {args.n} (choose a larger --from; the default, N, is just touching)" if steps == 0 else
             f"--to {args.to:g} is beyond what the model reaches at --k {args.k:g} (stop above "
             f"L = {partial.data['length'][-1]:.4g} D, lower --k or use --model soft)")
    kept = f"{', '.join(files)} kept{'' if steps else ' with no step'}, marked incomplete" if files else "nothing written"
    return f"{cause}: {where}; {kept} ({steps} steps)"


def _transition_tol(args):
    """The bracket of the located transitions: --transition-tol, else 0.002 D or --step if smaller; None with
    --no-transitions."""
    if getattr(args, "no_transitions", False):
        return None
    return min(DEFAULT_TRANSITION_TOL, args.step) if args.transition_tol is None else args.transition_tol


def _bifurcation_tol(args):
    """The bracket of the located bifurcations (``--bifurcations``, ``--branches``), else None."""
    return DEFAULT_BIFURCATION_TOL if args.bifurcations or args.branches else None


def _check_brackets(args):
    """The brackets the options set, against ``--step``, named as options (the settings refuse them as
    ``transition_tol``, ``min_step``, ``bifurcation_tol``: no such options)."""
    from .protocol.settings import MIN_LENGTH_TOL

    tol = _bifurcation_tol(args)
    if tol is not None and args.step < tol:
        flag = "--branches" if args.branches else "--bifurcations"
        raise ValueError(f"--step {args.step:g} is below the bifurcation bracket {tol:g} D that {flag} uses; "
                         f"use --step >= {tol:g}")
    for option, value in (("--transition-tol", args.transition_tol), ("--min-step", args.min_step)):
        if value is not None and not MIN_LENGTH_TOL <= value <= args.step:
            raise ValueError(f"{option} {value:g} must lie in [{MIN_LENGTH_TOL:g}, {args.step:g}] D "
                             f"(at least the round-off floor, at most --step {args.step:g})")


def _check_start(args):
    """``--from`` no larger than the chain's length N (D): the bubbles must touch both caps."""
    if args.start is not None and args.start > args.n:
        raise ValueError(f"--from {args.start:g} must not exceed N = {args.n} D (the length of the chain of "
                         "--n bubbles: beyond it they do not touch both caps)")


def _check_vary(args):
    """--vary k: --length given (≤ N), --from or --k the first trap ratio, no --rpm; --length only with --vary k."""
    if args.vary == "L":
        if args.length is not None:
            raise ValueError("--length is the fixed L of --vary k: drop it, or give --vary k")
        return
    if args.length is None:
        raise ValueError("--vary k needs --length, the fixed cap separation L/D")
    if args.length > args.n:
        raise ValueError(f"--length {args.length:g} must not exceed N = {args.n} D (the length of the chain of --n "
                         "bubbles: beyond it they do not touch both caps)")
    if args.rpm is not None:
        raise ValueError("--rpm gives one trap: with --vary k give the trap ratios as --from and --to")
    if args.branches:
        raise ValueError("--branches follows the branches of a sweep in L: drop it with --vary k")
    if args.start is None and args.k is None:
        raise ValueError("--vary k needs the first trap ratio: --from (or --k)")
    if args.start is not None and args.k is not None and args.start != args.k:
        raise ValueError(f"--from {args.start:g} and --k {args.k:g} both give the first trap ratio of --vary k: "
                         "give one")


def _run_sweep(args, out, traj, plot, overwrite=None):
    from .storage import partial_path
    from .system import make_system
    from .protocol.sweep import SweepError, sweep

    if args.no_transitions and args.transition_tol is not None:
        raise ValueError("--transition-tol and --no-transitions exclude each other: give one")
    _check_vary(args)
    if args.vary == "L":
        _check_start(args)
    _check_brackets(args)
    overwrite = args.overwrite if overwrite is None else overwrite
    # with --branches an interrupted run's file is resumed: sweep() tells it from a file to keep
    check_outputs({"--out": out, "--traj": traj, "--plot": plot}, overwrite=overwrite or args.branches,
                  images=("--plot",), hdf5=("--out",))
    existed = {path for path in (out, traj) if path and os.path.exists(path)}
    params = _calculator_parameters(args)
    if args.vary == "k":
        k = args.k if args.start is None else args.start
        atoms = make_system(args.model, args.n, k, seed=args.seed, **params)
        start = None
    else:
        k = _trap_ratio(args, default=None if args.command == "sweep" else DEMO["k"])
        atoms = make_system(args.model, args.n, k, length=args.start, seed=args.seed, **params)
        start = None
    t0 = time.perf_counter()
    tol, bifurcation_tol = _transition_tol(args), _bifurcation_tol(args)
    branches = {"depth": args.branch_depth, "width": args.branch_width} if args.branches else None
    try:
        if args.vary == "k":  # the chain compressed at the first k from L = N to --length: the default path
            from .protocol.sweep import compress_first

            compress_first(atoms, args.length, _settings(args, None))
        result = sweep(atoms, to=args.to, step=args.step, start=start, settings=_settings(args, tol, bifurcation_tol),
                       h5=out, traj=traj, plot=plot, branches=branches, overwrite=overwrite,
                       progress=not args.no_progress, vary=args.vary)
    except SweepError as exc:
        files = [partial_path(p) if p in existed else p for p in (out, traj) if p]
        raise ValueError(_model_limit(exc, args, [p for p in files if os.path.exists(p)])) from exc
    elapsed = time.perf_counter() - t0
    if result.resumed:
        print(f"{out}: the main path ({len(result.length)} steps) of the interrupted run read; its branch tree built")
    print(summary_table(result.data, args.vary))
    where, unit = ("L/D", "D") if args.vary == "L" else ("k", "in k")
    if tol is not None:
        print(f"transitions, bracket {tol:g} {unit} ({where}: before -> after): {transitions_text(result.data)}")
    if args.bifurcations or args.branches:
        print(f"bifurcations, bracket {DEFAULT_BIFURCATION_TOL:g} {unit} ({where}: kind (before -> after)): "
              f"{bifurcations_text(result.data)}")
    if args.branches:
        print(branches_text(result.tree))
    ok = int(result.converged.sum())
    print(f"{len(result.length)} steps ({ok} converged) in {elapsed:.1f} s; wrote "
          + ", ".join(p for p in (out, traj, plot) if p))
    return 0 if ok == len(result.length) else 1


def _run_diagram(args):
    from .protocol.diagram import diagram, parse_range
    from .protocol.workers import Terminated
    from .plotting import plot_diagram

    ks = parse_range(args.k)
    _check_start(args)
    _check_brackets(args)
    check_outputs({"--out": args.out, "--plot": args.plot}, overwrite=True, images=("--plot",),  # clash, folders
                  hdf5=("--out",))
    check_outputs({"--plot": args.plot}, overwrite=args.overwrite)  # --out: diagram() resumes or refuses
    if args.boundaries and not (args.bifurcations or args.branches):
        raise ValueError("--boundaries needs --bifurcations: the curves start from the columns' located "
                         "folds and pitchforks")
    if args.boundaries_csv and not args.boundaries:
        raise ValueError("--boundaries-csv needs --boundaries")
    check_outputs({"--boundaries-csv": args.boundaries_csv}, overwrite=args.overwrite)
    params = _calculator_parameters(args)
    t0 = time.perf_counter()
    if args.rows is None and (args.row_step is not None or args.row_spin != "up"):
        raise ValueError("--row-step and --row-spin need --rows")
    rows = None if args.rows is None else parse_range(args.rows, "--rows (cap separations L/D)")
    try:
        result = diagram(args.model, args.n, ks, to=args.to, step=args.step, start=args.start, out=args.out,
                         workers=args.workers, progress=not args.no_progress, seed=args.seed,
                         settings=_settings(args, _transition_tol(args), _bifurcation_tol(args)),
                         cycle=args.cycle,
                         branches={"depth": args.branch_depth, "width": args.branch_width} if args.branches else None,
                         overwrite=args.overwrite, rows=rows, row_step=args.row_step, row_spin=args.row_spin,
                         **params)
    except Terminated as stop:  # SIGTERM: the workers stopped, the finished columns saved
        print(f"ase-bubbles: terminated (SIGTERM); {args.out} holds every finished column: run the same "
              "command again to resume", file=sys.stderr)
        return stop.code
    elapsed = time.perf_counter() - t0
    curves = None
    if args.boundaries and result.columns:
        from .protocol.boundaries import boundary_arrays, boundary_curves, write_boundaries, write_csv

        t1 = time.process_time()
        found = boundary_curves(result)
        write_boundaries(args.out, found)
        curves = boundary_arrays(found)
        if args.boundaries_csv:
            write_csv(args.boundaries_csv, curves)
        print(f"{len(found)} boundary curves in {time.process_time() - t1:.1f} s CPU:")
        for curve in found:
            ends = "; ".join(f"{e.name} at L = {e.length:.6f}, k = {e.k:.6g}" for e in curve.ends)
            print(f"  {curve.kind} ({curve.before} -> {curve.after}), {len(curve.ks)} points, "
                  f"k {curve.ks.min():.4g}-{curve.ks.max():.4g}: {ends}")
    if args.plot and result.columns:  # nothing to draw if every column failed
        plot_diagram(result, args.plot, boundaries=curves)
    print(f"{'k':>8}  transitions (L/D: before -> after)")
    for column in result.columns:
        print(f"{column.k:8.4g}  " + transitions_text(column.data))
        if args.bifurcations or args.branches:
            print(f"{'':8}  bifurcations: " + bifurcations_text(column.data))
        if args.branches:
            count = np.asarray(column.data.get("coexisting_count", []))
            both = [f"{L:.2f} ({labels})" for L, labels, c in
                    zip(column.data["length"], column.data.get("coexisting", []), count) if c >= 2]
            print(f"{'':8}  branches: {len(column.data.get('branches', {}))}; >= 2 stable homogeneous structures at "
                  + (", ".join(both) if both else "no length"))
        if args.cycle:
            back = list(zip(column.data.get("decompression_length", ()), column.data.get("decompression_structure", ())))
            changes = [f"{la:.2f}-{lb:.2f}: {a} -> {b}" for (la, a), (lb, b) in zip(back[:-1], back[1:]) if a != b]
            print(f"{'':8}  decompression (label changes between grid steps, L/D): "
                  + ("; ".join(changes) if changes else "(none)"))
            differ = column.data.get("hysteresis_length", [])
            print(f"{'':8}  labels differ at {len(differ)} lengths"
                  + (f" ({', '.join(f'{x:.3f}' for x in differ)})" if len(differ) else ""))
    for column in result.failed:
        print(f"{column.k:8.4g}  FAILED after {len(column.data.get('length', ()))} steps: {column.reason}")
    if rows is not None:
        from .protocol.diagram import shared_labels

        print(f"{'L/D':>8}  row (spin-{args.row_spin}) transitions (k: before -> after)")
        for row in result.rows:
            print(f"{row.length:8.4g}  " + transitions_text(row.data))
            if args.bifurcations:
                print(f"{'':8}  bifurcations: " + bifurcations_text(row.data))
        for row in result.failed_rows:
            print(f"{row.length:8.4g}  row FAILED after {len(row.data.get('k', ()))} steps: {row.reason}")
        shared = shared_labels(result)
        differ = [f"(L {L:g}, k {k:g}): column {a}, row {b}" for L, k, a, b in shared if a != b]
        print(f"rows and columns share {len(shared)} grid points; labels differ at {len(differ)}"
              + (": " + "; ".join(differ) if differ else ""))
    bad = sum(int((~c.data["converged"].astype(bool)).sum()) for c in result.columns)
    print(f"{len(result.columns)} columns in {elapsed:.1f} s ({bad} unconverged steps"
          + (f", {len(result.failed)} columns failed: run the same command again to retry them" if result.failed
             else "") + "); wrote " + ", ".join(p for p in (args.out, args.plot) if p))
    return 3 if result.failed else 0 if bad == 0 else 1


def _run_scene(args):
    from .scene import load_scene, run_scene

    scene = load_scene(args.scene)
    if not any(getattr(scene.outputs, key) for key in ("h5", "traj", "plot", "local", "gallery")):
        print(f"warning: {args.scene} has no [outputs]: the scene runs and writes nothing (add e.g. [outputs] "
              'h5 = "{name}.h5"; docs/scenes.md)', file=sys.stderr)
    if args.outdir is not None:
        make_folder("--outdir", args.outdir)
    t0 = time.perf_counter()
    runs = run_scene(scene, outdir=args.outdir, progress=not args.no_progress, overwrite=args.overwrite)
    elapsed = time.perf_counter() - t0
    bad = 0
    for run in runs:
        data = run.result.data
        ok = int(data["converged"].sum())
        bad += len(data["converged"]) - ok
        print(f"{scene.name} N={run.n} {run.leg}: {len(data['length'])} steps ({ok} converged), "
              + (f"k {data['k'][0]:.4g} -> {data['k'][-1]:.4g} at L = {data['length'][0]:.4g} D"
                 if run.leg == "spin" else f"L {data['length'][0]:.4g} -> {data['length'][-1]:.4g} D")
              + f", last structure {data['structure'][-1]}, "
              f"cap forces {np.round(data['cap_force'][-1], 6).tolist()}")
    from .scene import gallery_path

    files = [f for run in runs for f in run.files] + [f for f in [gallery_path(scene, args.outdir)] if f]
    print(f"{len(runs)} runs in {elapsed:.1f} s" + ("; wrote " + ", ".join(files) if files else ""))
    return 0 if bad == 0 else 1


def _check_output_of(args, out, images=()):
    """``--out`` of a command that reads ``args.file``: not the input, and not replaced without ``--overwrite``."""
    if os.path.exists(args.file) and os.path.exists(out) and os.path.samefile(out, args.file):
        raise ValueError(f"--out {out} is the input file {args.file}: give another output file")
    check_outputs({"--out": out}, overwrite=args.overwrite, images=images)


def _run_export(args):
    from .aseio import sweep_frames, write_extxyz
    from .storage import output_lock

    out = args.out or os.path.splitext(args.file)[0] + "." + args.format
    _check_output_of(args, out)
    with output_lock(out):
        frames = sweep_frames(args.file)
        write_extxyz(out, frames, overwrite=args.overwrite)
    print(f"wrote {out}: {len(frames)} frames (per particle: radius, diameters, contacts; per frame: L, structure, "
          "cap_force_bottom, cap_force_top, energy (the calculator's: ase_bubbles.aseio.restore adds the trap's), trap)")
    return 0


def _run_view(args):
    import shlex
    import subprocess
    import tempfile

    from .aseio import SIDE_VIEW, check_display, check_rotations, gui_command

    rotations = SIDE_VIEW if args.rotations is None else check_rotations("--rotations", args.rotations)
    if not os.path.exists(args.file):
        raise ValueError(f"{args.file}: no such file")
    if not args.dry_run:
        check_display()
    with tempfile.TemporaryDirectory(prefix="ase-bubbles-view-") as workdir:
        command = gui_command(args.file, workdir, rotations=rotations)
        if args.dry_run:
            print(shlex.join(command))
            return 0
        print("ase gui: lengths shown in Angstrom are D, energies in eV are the model's unit "
              "(k_b*D^2 or gamma*D^2)", file=sys.stderr)
        return subprocess.run(command).returncode


def _run_lab(args):
    """``ase-bubbles lab``: what the experiment defines — the trap constant k (N/m), L/D — always; the
    ratio k/γ or k/k_b (and the force unit) when the model's stiffness is given."""
    from . import lab

    inputs = _lab_inputs(args)
    unit = "gamma" if args.model == "mw" else "k_b"
    if (args.rpm is None) == (args.ratio is None):
        raise ValueError("give one of --rpm (to get the ratio) and --ratio (to get the rpm)")
    if args.length is not None:
        lab.check_input("length", args.length, LAB_OPTIONS)
    stiffness = args.surface_tension if args.model == "mw" else (args.stiffness or args.surface_tension)
    need = "--surface-tension (mN/m)" if args.model == "mw" else "--stiffness (N/m) or --surface-tension (mN/m)"
    if stiffness is None and args.ratio is not None:
        raise ValueError(f"--ratio needs {need}: the rpm of a ratio k/{unit} depends on {unit}")
    rpm = args.rpm if args.ratio is None else lab.rotation_rate(args.model, args.ratio, **inputs)
    # every input checked (named as options) before anything is printed
    k = lab.trap_constant(rpm, args.liquid_density, args.density, args.diameter, args.volume, names=LAB_OPTIONS)
    if stiffness is not None:
        ratio = args.ratio if args.ratio is not None else lab.trap_ratio(args.model, rpm, **inputs)
    d, v = lab.particle_size(args.diameter, args.volume)
    print(f"D = {d / lab.MM:.4g} mm, V = {v / lab.MM ** 3:.4g} mm^3, liquid {args.liquid_density:g} g/cm^3"
          + (" (water at 20 °C, the default of --liquid-density)" if args.liquid_density == 0.998 else "")
          + f", delta rho = {lab.density_difference(args.liquid_density, args.density):.4g} kg/m^3")
    print(f"omega = {lab.angular_frequency(rpm):.5g} rad/s ({rpm:.5g} rpm)")
    print(f"k = delta rho V omega^2 = {k:.5g} N/m")
    if args.length is not None:
        print(f"L = {args.length:g} mm = {lab.length_in_diameters(args.length, args.diameter, args.volume):.5g} D")
    if stiffness is None:  # hard beads: no surface tension; the ratio needs the model's stiffness
        print(f"k/{unit}: give {need} for the ratio the model takes")
        return 0
    print(f"k/{unit} = {ratio:.5g}    (ase-bubbles ... --model {args.model} --k {ratio:.5g})")
    force = lab.force_unit(args.model, args.diameter, args.volume, args.surface_tension, args.stiffness)
    print(f"force unit {unit}*D = {force:.5g} N")
    return 0


def _show_warning(message, category, filename, lineno, file=None, line=None):
    """One line per warning, no source line: ``ase-bubbles: warning: <message>``."""
    text = " ".join(str(message).split())
    print(f"ase-bubbles: warning: {text}", file=sys.stderr if file is None else file)


def _run_command(args):
    """Run the parsed command ``args``; returns its exit status (:func:`main` turns errors into statuses)."""
    if args.command == "export":
        return _run_export(args)
    if args.command == "view":
        return _run_view(args)
    if args.command == "lab":
        return _run_lab(args)
    if args.command == "gui-config":
        print(resources.files("ase_bubbles") / "data" / "gui.ini")
        return 0
    if args.command == "plot":
        from .plotting import plot_file

        _check_output_of(args, args.out, images=("--out",))
        kind = plot_file(args.file, args.out, overwrite=args.overwrite)
        print(f"wrote {args.out} ({kind} picture of {args.file})")
        return 0
    if args.command == "diagram":
        return _run_diagram(args)
    if args.command == "run":
        return _run_scene(args)
    if args.command == "demo":
        make_folder("--outdir", args.outdir)
        base = os.path.join(args.outdir, "demo")
        return _run_sweep(args, base + ".h5", base + ".traj", base + ".png", overwrite=True)
    return _run_sweep(args, args.out, args.traj, args.plot)


def main(argv=None):
    """Run ``ase-bubbles`` with ``argv`` (default ``sys.argv[1:]``); returns the exit status (:data:`EXIT_CODES`)."""
    parser = build_parser()
    args = parser.parse_args(argv)  # --version, --help: done here, nothing heavy imported (docs/performance.md)
    from .protocol.diagram import DiagramError
    from .protocol.sweep import SweepError
    from .storage import OutputError

    _branch_settings(parser, args)
    shown = warnings.showwarning
    warnings.showwarning = _show_warning
    from .threads import blas_threads

    try:
        with blas_threads():  # one BLAS thread for the small dense algebra, unless the user chose
            return _run_command(args)
    except OutputError as exc:  # a write failed (full disk, size limit): the message says what is on disk
        print(f"ase-bubbles: error: {exc}", file=sys.stderr)
        return 4
    except (ValueError, OSError, SweepError) as exc:  # SweepError here: a scene's sweep at a model limit
        print(f"ase-bubbles: error: {exc}", file=sys.stderr)
        return 2
    except DiagramError as exc:
        print(f"ase-bubbles: error: {exc}; the finished columns are saved, run it again to resume", file=sys.stderr)
        return 3
    except KeyboardInterrupt:
        print("ase-bubbles: interrupted; the output files hold every finished step", file=sys.stderr)
        return 130
    finally:
        warnings.showwarning = shown


if __name__ == "__main__":
    sys.exit(main())
