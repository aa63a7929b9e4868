"""Pack build/LinkageDrive.ssp from ssp/ and the built FMUs: the command line of harness.ssp.pack.

    python build/pack_ssp.py --fmu-dir build/fmus --out build/LinkageDrive.ssp
"""
import sys

from harness.ssp.pack import SspPackError, main, pack_problems, pack_ssp, ssv_files  # noqa: F401

if __name__ == "__main__":
    sys.exit(main())
