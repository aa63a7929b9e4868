"""harness: the paper's experiments run with the built FMUs, and the report (``python -m harness --help``;
the scenarios: :data:`harness.scenarios.SCENARIOS`; the FMU driver :mod:`harness.fmi`).
"""
import os

# Small matrices (tens of DOFs): a multi-threaded BLAS only adds contention. Set before numpy is
# imported; an explicit setting by the user wins.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")
