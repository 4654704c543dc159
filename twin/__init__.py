"""amb-twin: a 40 kHz digital twin of a magnetically levitated, flexible, gyroscopic spindle."""
import os

# The linear models work on many small matrices (8 x 8 solves per frequency, 150 x 150
# eigenvalue problems per speed), where OpenBLAS's threads only add overhead: on the
# 2-core development machine under load, eigvals of a 152 x 152 matrix took 67 ms with
# the default threads and 6.6 ms with one. Set before numpy loads BLAS; a user's own
# setting wins.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
