"""harness: the paper's experiments run with the built FMUs, and the report.

Scenarios (``run_<name>(out_dir, *, quick=False, progress=True, ...) -> harness.report.Result``)
are listed in :data:`harness.scenarios.SCENARIOS`; the command line is
``python -m harness <subcommand> --help``. The FMU driver is :mod:`harness.fmi`, the
co-simulation master :mod:`harness.master`.
"""
import os

# The FMUs and the core step small matrices (tens of DOFs): a multi-threaded BLAS only adds
# contention. Set before numpy is imported (python -m harness ... imports this first); an
# explicit setting by the user wins.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")
