"""Reference DBSCAN: scikit-learn on points written by rmi, for tests and the DBSCAN benchmark.

Usage: $RMI_PYTHON scripts/dbscan_sklearn.py POINTS N D EPS MIN_SAMPLES [REPEATS]

POINTS is a raw little-endian float64 file of N x D values (row-major). Prints one
JSON object: {"labels": [...], "core": [...], "seconds": [one per repeat]}, with
labels -1 for noise, timing DBSCAN(eps, min_samples).fit only (single thread).
"""
import json
import sys
import time

import numpy as np
from sklearn.cluster import DBSCAN


def main():
    if len(sys.argv) not in (6, 7):
        sys.exit(__doc__)
    path, n, d, eps, min_samples = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), float(sys.argv[4]), int(sys.argv[5])
    repeats = int(sys.argv[6]) if len(sys.argv) == 7 else 1
    x = np.fromfile(path, dtype="<f8")
    if x.size != n * d:
        sys.exit(f"{path}: expected {n * d} float64 values, found {x.size}")
    x = x.reshape(n, d)
    seconds = []
    model = None
    for _ in range(repeats):
        model = DBSCAN(eps=eps, min_samples=min_samples, n_jobs=1)
        t0 = time.perf_counter()
        model.fit(x)
        seconds.append(time.perf_counter() - t0)
    core = np.zeros(n, dtype=bool)
    core[model.core_sample_indices_] = True
    print(json.dumps({"labels": model.labels_.tolist(), "core": core.tolist(), "seconds": seconds}))


if __name__ == "__main__":
    main()
