"""harness: the paper's experiments run with the built FMUs, and the report.

Scenarios (``run_<name>(out_dir, *, quick=False, progress=True, ...) -> harness.report.Result``)
are listed in :data:`harness.scenarios.SCENARIOS`; the command line is
``python -m harness <subcommand> --help``. The FMU driver is :mod:`harness.fmi`, the
co-simulation master :mod:`harness.master`.
"""
