"""What the linear response costs on one sample, on one core.

    python benches/linear_cost.py SAMPLE.npz [--repeat 3]

Times, with one thread everywhere (rayon, BLAS): the contacts at rest, the assembly of
``K`` (Rust, triplet-free row assembly into CSR), the SuperLU factorisation, 11 point
loads and the vertical and 45° uniform loads. Prints the medians over ``--repeat``
fresh solvers and the size of the problem. The times are CPU seconds of this
(single-threaded) process, which a machine shared with other jobs inflates far less
than wall-clock time; the wall-clock total is printed beside them.
"""

import os

for var in ("RAYON_NUM_THREADS", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[var] = "1"

import argparse  # noqa: E402
import json  # noqa: E402
import time  # noqa: E402

clock = time.process_time

import numpy as np  # noqa: E402
import scipy.sparse as sp  # noqa: E402
from scipy.sparse.linalg import splu  # noqa: E402

import granrs  # noqa: E402
from granrs.ensemble import load_positions  # noqa: E402
from granrs.linear import LinearSolver  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("sample")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--sliding", default="consistent")
    a = ap.parse_args()
    sample = granrs.Simulation.load(a.sample)
    LinearSolver(sample).point_load(0.5 * sample.width)       # imports scipy, warms caches
    runs = []
    for _ in range(a.repeat):
        w0 = time.perf_counter()
        t0 = clock()
        sol = LinearSolver(sample, sliding=a.sliding)
        t1 = clock()
        K = sol.stiffness()
        t2 = clock()
        point = []
        for x in load_positions(sample.width, 11):
            s = clock()
            sol.point_load(float(x))
            point.append(clock() - s)
        s = clock()
        sol.uniform_load(angle=90.0)
        sol.uniform_load(angle=45.0)
        uni = clock() - s
        sys_ = next(iter(sol._systems.values()))
        # Assembly and factorisation alone, on the CPU clock.
        mask = np.zeros(len(sol.on_bound), dtype=bool)
        s = clock()
        rat, rot = sol._core.floppy(mask)
        indptr, indices, data, disk, comp = sol._core.assemble(mask, rat, rot)
        s1 = clock()
        Kc = sp.csc_array(sp.csr_array((data, indices, indptr), shape=(len(disk), len(disk))))
        splu(Kc, permc_spec="COLAMD")
        s2 = clock()
        runs.append({"contacts_s": t1 - t0, "assemble_s": s1 - s, "factor_s": s2 - s1,
                     "stiffness_total_s": t2 - t1, "point_median_s": float(np.median(point)),
                     "point_11_s": float(np.sum(point)), "uniform_2_s": uni,
                     "factor_plus_13_loads_s": (t2 - t1) + float(np.sum(point)) + uni,
                     "all_s": clock() - t0, "all_wall_s": time.perf_counter() - w0})
    med = {k: float(np.median([r[k] for r in runs])) for k in runs[0]}
    lu = sys_.lu
    info = {"n_disks": sample.n_disks, "n_coordinates": K.shape[0], "nnz_K": int(K.nnz),
            "nnz_LU": int(lu.L.nnz + lu.U.nnz), "contacts": len(sol.contacts["i"]),
            "on_bound": int(sol.on_bound.sum()), "asymmetry_max": float(abs(K - K.T).max()),
            "K_max": float(abs(K).max())}
    print(json.dumps({"median_s": med, "problem": info}, indent=1))


if __name__ == "__main__":
    main()
