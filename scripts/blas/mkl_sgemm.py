"""Intel MKL's sgemm on the training's matmul shapes, for docs/BENCHMARKS.md ("Would another
BLAS help?"). Not part of reg (which has no Python); a comparison point for candle's gemm,
whose rate on the same shapes `reg bench --only train` prints (`matmul` rows).

    python3 -m venv /tmp/blas && /tmp/blas/bin/pip install mkl numpy
    /tmp/blas/bin/python scripts/blas/mkl_sgemm.py 1     # threads
    /tmp/blas/bin/python scripts/blas/mkl_sgemm.py 2

Prints GFLOP/s, best of 5 x 400 products after 50 untimed ones.
"""
import ctypes
import glob
import os
import sys
import time

import numpy as np

ROW_MAJOR, NO_TRANS = 101, 111


def load_mkl():
    libs = glob.glob(os.path.join(sys.prefix, "lib", "libmkl_rt.so*"))
    if not libs:
        sys.exit(f"no libmkl_rt.so under {sys.prefix}/lib: pip install mkl in this environment")
    return ctypes.CDLL(sorted(libs)[-1])


def rate(lib, m, k, n, reps=400, rounds=5):
    a = np.random.rand(m, k).astype(np.float32)
    b = np.random.rand(k, n).astype(np.float32)
    c = np.zeros((m, n), np.float32)
    fp = ctypes.POINTER(ctypes.c_float)
    pa, pb, pc = (x.ctypes.data_as(fp) for x in (a, b, c))
    one, zero = ctypes.c_float(1.0), ctypes.c_float(0.0)

    def product():
        lib.cblas_sgemm(ROW_MAJOR, NO_TRANS, NO_TRANS, m, n, k, one, pa, k, pb, n, zero, pc, n)

    for _ in range(50):
        product()
    best = 0.0
    for _ in range(rounds):
        start = time.perf_counter()
        for _ in range(reps):
            product()
        best = max(best, 2 * m * k * n * reps / (time.perf_counter() - start) / 1e9)
    assert np.allclose(c, a @ b, rtol=1e-4), "MKL's product differs from NumPy's"
    return best


def main():
    threads = int(sys.argv[1]) if len(sys.argv) > 1 else 1
    lib = load_mkl()
    lib.MKL_Set_Num_Threads(ctypes.c_int(threads))
    for m, k, n in [(512, 256, 256), (256, 512, 256), (512, 256, 14)]:
        print(f"mkl threads={threads} {m}x{k}*{k}x{n}: {rate(lib, m, k, n):.1f} GFLOP/s")


if __name__ == "__main__":
    main()
