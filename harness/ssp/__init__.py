"""The LinkageDrive SSP: reading (:mod:`.read`), validation (:mod:`.validate`), packing
(:mod:`.pack`), running with our master or libcosim (:mod:`.run`, :mod:`.libcosim`).

The source files are in the repository's ``ssp/`` folder (``ssp/README.md``);
``python build/build.py`` packs them with the built FMUs into ``build/LinkageDrive.ssp``.
"""
from .libcosim import LibcosimError, libcosim_run
from .pack import SspPackError, pack_problems, pack_ssp
from .read import (NS, SSD_NAME, Component, Connection, Connector, MasterSettings, Parameter, SspFormatError,
                   SystemModel, apply_parameter_set, read_ssv, read_ssv_units, read_system, split_name)
from .validate import (interface_problems, prefix_problems, range_problems, schema_dir, schema_problems,
                       source_problems, validate_ssp)

__all__ = ["LibcosimError", "libcosim_run", "SspPackError", "pack_problems", "pack_ssp", "NS", "SSD_NAME",
           "Component", "Connection", "Connector", "MasterSettings", "Parameter", "SspFormatError",
           "SystemModel", "apply_parameter_set", "read_ssv", "read_ssv_units", "read_system", "split_name",
           "interface_problems", "prefix_problems", "range_problems", "schema_dir", "schema_problems",
           "source_problems", "validate_ssp"]
