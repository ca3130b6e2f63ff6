"""A many-column stability diagram on a dask.distributed LocalCluster and on the process pool.

    python benchmarks/dask_diagram.py [--columns 200] [--n 30] [--workers 2] [--model soft]
                                      [--to 15] [--step 0.25] [--quick]

Runs the same diagram (``--columns`` trap ratios k from 0.01 to 2, N bubbles, L = N -> ``--to``)
once on a LocalCluster of ``--workers`` worker processes (one thread each) and once on the
default process pool of as many workers, checks that every dataset of every column is
array-equal between the two files, and prints a Markdown table (copied into
docs/structures.md with the machine line and the load).  ``--quick``: 8 columns at N = 10.
"""

import argparse
import os
import tempfile
import time

from _common import machine

import numpy as np

from ase_bubbles.protocol.diagram import diagram, read_diagram


def identical(a, b):
    """Number of columns and whether every dataset of every column is array-equal."""
    if a.ks.tolist() != b.ks.tolist():
        return False
    for ca, cb in zip(a.columns, b.columns):
        if set(ca.data) != set(cb.data):
            return False
        for key in ca.data:
            if not np.array_equal(ca.data[key], cb.data[key]):
                return False
    return True


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--columns", type=int, default=200)
    p.add_argument("--n", type=int, default=30)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--model", default="soft")
    p.add_argument("--to", type=float, default=15.0)
    p.add_argument("--step", type=float, default=0.25)
    p.add_argument("--quick", action="store_true")
    args = p.parse_args()
    if args.quick:
        args.columns, args.n, args.to = 8, 10, 5.0
    import distributed

    ks = np.round(np.linspace(0.01, 2.0, args.columns), 12)
    settings = dict(model=args.model, n=args.n, to=args.to, step=args.step)
    print(machine())
    print(f"load before: {os.getloadavg()[0]:.1f}")
    print(f"{args.model}, N = {args.n}, {args.columns} columns k = 0.01..2, L = {args.n} -> {args.to}, "
          f"dL = {args.step}, default optimiser, fmax = 1e-6")
    print()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        files = {name: os.path.join(tmp, f"{name}.h5") for name in ("dask", "pool")}
        t0 = time.perf_counter()
        with distributed.LocalCluster(n_workers=args.workers, threads_per_worker=1, processes=True,
                                      dashboard_address=None) as cluster, distributed.Client(cluster) as client:
            started = time.perf_counter() - t0
            t1 = time.perf_counter()
            diagram(ks=ks, out=files["dask"], executor=client, progress=True, **settings)
            rows.append(("dask LocalCluster", time.perf_counter() - t1, started))
        t1 = time.perf_counter()
        diagram(ks=ks, out=files["pool"], workers=args.workers, progress=True, **settings)
        rows.append(("process pool (default)", time.perf_counter() - t1, 0.0))
        same = identical(read_diagram(files["dask"]), read_diagram(files["pool"]))
        steps = sum(len(c.data["length"]) for c in read_diagram(files["pool"]).columns)
    print()
    print("| executor | workers | columns | recorded steps | wall time | columns / s | cluster start |")
    print("|---|---:|---:|---:|---:|---:|---:|")
    for name, wall, start in rows:
        print(f"| {name} | {args.workers} | {args.columns} | {steps} | {wall:.0f} s | {args.columns / wall:.2f} "
              f"| {start:.1f} s |")
    print()
    print(f"datasets of every column array-equal between the two files: {same}")
    print(f"load after: {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
