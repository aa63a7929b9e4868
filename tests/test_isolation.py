"""Each FMU runs its own bundled Python code, whatever else the process has loaded.

Three builds of ElasticLinkage in one fmpy process (this test process, which has imported the
source tree's `linkdamp` itself): the original O; A, whose slave module adds
`getattr(linkdamp, "TORQUE_OFFSET", 0.0)` to crank_torque; B, the same slave module with a bundled
`linkdamp` that defines TORQUE_OFFSET = 1.2345
BUNDLED = {"ElasticLinkage", "linkdamp", "linkdamp_fmi", "pythonfmu"}. Same model identifier, same module names, same
GUID. Each must give its own answer: A = O exactly, B = O + 1.2345, and the host's `linkdamp`
stays the host's (build/export/fmu_import.py).
"""
from __future__ import annotations

import sys

import linkdamp  # the source tree's, imported by the host before any FMU
from fmu_tools import patched_fmu

OFFSET = 1.2345
BUNDLED = {"ElasticLinkage", "linkdamp", "linkdamp_fmi", "pythonfmu"}
SLAVE_PATCH = b'''

import linkdamp as _bundled_linkdamp
_update_outputs = ElasticLinkage.update_outputs


def _update_outputs_with_offset(self):
    _update_outputs(self)
    self.crank_torque += getattr(_bundled_linkdamp, "TORQUE_OFFSET", 0.0)


ElasticLinkage.update_outputs = _update_outputs_with_offset
'''


def _crank_torque(open_fmu, fmu) -> float:
    inst = open_fmu(fmu)
    assert inst.initialize() == 0
    for k in range(3):
        assert inst.step(k * 1e-3, 1e-3) == 0
    return inst.get("crank_torque")


def test_two_versions_of_one_fmu_in_one_process_each_run_their_own_code(fmu_paths, tmp_path, open_fmu):
    original = fmu_paths["ElasticLinkage"]
    a = patched_fmu(original, tmp_path / "A" / "ElasticLinkage.fmu",
                    {"resources/ElasticLinkage.py": lambda src: src + SLAVE_PATCH})
    b = patched_fmu(original, tmp_path / "B" / "ElasticLinkage.fmu",
                    {"resources/ElasticLinkage.py": lambda src: src + SLAVE_PATCH,
                     "resources/linkdamp/__init__.py": lambda src: src + f"\nTORQUE_OFFSET = {OFFSET!r}\n".encode()})
    host_linkdamp = sys.modules["linkdamp"]
    host_modules = {k: v for k, v in sys.modules.items() if k.partition(".")[0] in BUNDLED}
    # B first, then O and A, then B again: whichever was loaded before must not leak into the next
    tb = _crank_torque(open_fmu, b)
    to = _crank_torque(open_fmu, original)
    ta = _crank_torque(open_fmu, a)
    tb2 = _crank_torque(open_fmu, b)
    assert to != 0.0
    assert ta == to, "A (offset 0 in its bundled linkdamp) must equal the original"
    assert tb == tb2 == to + OFFSET, (tb, tb2, to)
    assert sys.modules["linkdamp"] is host_linkdamp is linkdamp and not hasattr(linkdamp, "TORQUE_OFFSET")
    # the host's own modules of those names (the test session's linkdamp, linkdamp_fmi) untouched
    assert {k: v for k, v in sys.modules.items() if k.partition(".")[0] in BUNDLED} == host_modules


def test_instances_of_one_fmu_share_its_code_and_two_fmus_do_not(fmu_paths, open_fmu):
    x = open_fmu(fmu_paths["ElasticLinkage"], instance_name="x")
    y = open_fmu(fmu_paths["ElasticLinkage"], instance_name="y")
    m = open_fmu(fmu_paths["DcMotor"], instance_name="m")
    codes = sys.modules["_linkdamp_fmu_import_1"]._loaded.values()
    linkage = [c for c in codes if c.cls.__name__ == "ElasticLinkage" and "TORQUE_OFFSET" not in vars(
        c.modules["linkdamp"])]
    motor = [c for c in codes if c.cls.__name__ == "DcMotor"]
    assert len(linkage) >= 1 and len(motor) >= 1
    assert x.initialize() == 0 and y.initialize() == 0 and m.initialize() == 0
    assert all(c.modules["linkdamp"] is not d.modules["linkdamp"] for c in linkage for d in motor)
