"""Imported first by the command line: BLAS and OpenMP single-threaded unless the user set
them. lapkit's dense algebra is small (MUMPS's and HPIPM's factorisations of one NMPC
horizon); on the 2-core reference machine OpenBLAS's worker threads made them ≈ 1.5× slower
(bench/README.md), and parallel replay runs one process per core."""

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS"):
    os.environ.setdefault(_var, "1")
