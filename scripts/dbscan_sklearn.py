"""Reference DBSCAN: scikit-learn on points written by rmi, for tests and the DBSCAN benchmark.

Usage: $RMI_PYTHON scripts/dbscan_sklearn.py POINTS N D EPS MIN_SAMPLES [REPEATS [N_JOBS]]

POINTS is a raw little-endian float64 file of N x D values (row-major). Prints one
JSON object: {"labels": [...], "core": [...], "seconds": [one per repeat]}, with
labels -1 for noise, timing DBSCAN(eps, min_samples, n_jobs).fit only. N_JOBS 1 (the
default) is one thread: n_jobs=1 and, through threadpoolctl, one OpenMP/BLAS thread, since
scikit-learn's brute-force neighbour search (its choice above 15 dimensions) runs on
OpenMP threads whatever n_jobs says. N_JOBS -1 is scikit-learn's defaults on every core.
"""
import json
import sys
import time

import contextlib

import numpy as np
from sklearn.cluster import DBSCAN
from threadpoolctl import threadpool_limits


def main():
    if len(sys.argv) not in (6, 7, 8):
        sys.exit(__doc__)
    path, n, d, eps, min_samples = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), float(sys.argv[4]), int(sys.argv[5])
    repeats = int(sys.argv[6]) if len(sys.argv) >= 7 else 1
    n_jobs = int(sys.argv[7]) if len(sys.argv) == 8 else 1
    x = np.fromfile(path, dtype="<f8")
    if x.size != n * d:
        sys.exit(f"{path}: expected {n * d} float64 values, found {x.size}")
    x = x.reshape(n, d)
    seconds = []
    model = None
    limits = threadpool_limits(limits=1) if n_jobs == 1 else contextlib.nullcontext()
    with limits:
        for _ in range(repeats):
            model = DBSCAN(eps=eps, min_samples=min_samples, n_jobs=n_jobs)
            t0 = time.perf_counter()
            model.fit(x)
            seconds.append(time.perf_counter() - t0)
    core = np.zeros(n, dtype=bool)
    core[model.core_sample_indices_] = True
    print(json.dumps({"labels": model.labels_.tolist(), "core": core.tolist(), "seconds": seconds}))


if __name__ == "__main__":
    main()
