"""amb-twin: a 40 kHz digital twin of a magnetically levitated, flexible, gyroscopic spindle."""
import os

# The linear models work on many small matrices (8 x 8 solves per frequency, 150 x 150
# eigenvalue problems per speed), where OpenBLAS's threads only add overhead: on the
# 2-core development machine under load, eigvals of a 152 x 152 matrix took 67 ms with
# the default threads and 6.6 ms with one. Set before numpy loads BLAS; a user's own
# setting wins.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

#: the public Python interface (``twin/api.py``), loaded on first use so that ``import twin``
#: (and with it the command line) stays fast
_API = ("load_rig", "load_scenario", "load_params", "simulate", "log_channels", "read_log", "campbell",
        "sensitivity", "measure_sensitivity", "gamma", "design_controller", "record_adc", "run_firmware")


def __getattr__(name):
    if name in _API:
        from twin import api
        return getattr(api, name)
    raise AttributeError(f"module 'twin' has no attribute {name!r}")


def __dir__():
    return sorted(list(globals()) + list(_API))
