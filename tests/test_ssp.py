"""The LinkageDrive SSP: SSD and SSVs against the SSP 1.0 schemas, the reader,
the packer, and (with the built FMUs) the interfaces and a libcosim run."""
from __future__ import annotations

import math
import os
import shutil
import zipfile
from pathlib import Path

import numpy as np
import pytest
from lxml import etree

import xmlschema

from harness import ssp as m
from harness.ssp import pack
from linkdamp import fourbar, motor

ROOT = Path(__file__).resolve().parents[1]
SSP_DIR = ROOT / "ssp"
SSD = SSP_DIR / "SystemStructure.ssd"
SSVS = sorted((SSP_DIR / "parameters").glob("*.ssv"))
FMU_NAMES = ("DcMotor.fmu", "ElasticLinkage.fmu")

# The interface the SSD declares (kind, unit), written out independently of the slaves'
# tables; the FMU tests below also check the SSD against the built modelDescriptions.
INTERFACE = {
    "motor": {
        "voltage": ("input", "V"), "load_torque": ("input", "N.m"),
        "speed": ("output", "rad/s"), "angle": ("output", "rad"),
        "current": ("output", "A"), "motor_torque": ("output", "N.m"),
    },
    "linkage": {
        "crank_speed": ("input", "rad/s"),
        **{n: ("output", "1") for n in (
            "coupler_mid_strain", "rocker_mid_strain", "coupler_mid_strain_axial",
            "coupler_mid_strain_bending", "rocker_mid_strain_axial", "rocker_mid_strain_bending")},
        "coupler_mid_deflection": ("output", "m"), "rocker_mid_deflection": ("output", "m"),
        "crank_angle": ("output", "rad"), "rocker_angle": ("output", "rad"),
        "crank_torque": ("output", "N.m"), "crank_torque_mean": ("output", "N.m"),
    },
}
LINKAGE_PARAMETERS = {
    "damping_model", "damping_reading", "linear_loss_factor", "coupler_loss_factor",
    "crank_length", "frame_length", "coupler_length", "rocker_length", "link_width",
    "coupler_height", "rocker_height", "lumped_mass", "coupler_youngs_modulus",
    "coupler_density", "rocker_youngs_modulus", "rocker_density", "elements_per_link",
    "internal_step", "iteration_tolerance", "pade_tolerance", "initial_crank_angle",
    "axial_force_stiffening",
}


def _ssd_only_ssp(tmp_path, ssd_bytes: bytes | None = None) -> Path:
    """fmpy.ssp.ssd.read_ssd reads an SSD only from inside a zip."""
    path = tmp_path / "ssd_only.ssp"
    with zipfile.ZipFile(path, "w") as zf:
        zf.writestr("SystemStructure.ssd", ssd_bytes if ssd_bytes is not None else SSD.read_bytes())
    return path


# ------------------------------------------------------------------ schemas ---

def test_ssd_validates_against_the_ssp10_schema():
    root = etree.parse(str(SSD)).getroot()
    assert m.schema_problems(root, "ssd") == []
    assert m.prefix_problems(root) == []


def test_ssd_validates_against_the_xsd11_schema_with_inline_sets():
    """The XML Schema 1.1 variant validates the inline ssv:ParameterSets in place."""
    schema = xmlschema.XMLSchema11(os.path.join(m.schema_dir(), "SystemStructureDescription11.xsd"))
    schema.validate(str(SSD))
    bad = SSD.read_text().replace('<ssv:Integer value="1"/>', '<ssv:Integer value="1.5"/>', 1)
    assert not schema.is_valid(bad)


def test_the_eight_parameter_sets_exist():
    assert sorted(p.stem for p in SSVS) == sorted(
        ["rocker_h1p5", "rocker_h2p0", "rocker_h2p5", "damping_linear", "damping_parabolic",
         "damping_exponential", "damping_identified", "motor_flywheel"])


@pytest.mark.parametrize("path", SSVS, ids=lambda p: p.stem)
def test_ssv_validates_against_the_ssp10_schema(path):
    root = etree.parse(str(path)).getroot()
    assert m.schema_problems(root, "ssv") == []
    assert m.prefix_problems(root) == []
    assert root.get("name") == path.stem


def test_sources_have_no_problems():
    """Schemas plus units defined, names qualified, annotations consistent."""
    assert m.source_problems(SSD, SSVS) == []


# ------------------------------------------------------------ fmpy parses it ---

def test_fmpy_read_ssd_parses_components_connections_units(tmp_path):
    from fmpy.ssp.ssd import read_ssd

    ssd = read_ssd(str(_ssd_only_ssp(tmp_path)), validate=True)
    assert ssd.name == "LinkageDrive" and ssd.version == "1.0"
    components = {c.name: c for c in ssd.system.elements}
    assert {n: c.source for n, c in components.items()} == {
        "motor": "resources/DcMotor.fmu", "linkage": "resources/ElasticLinkage.fmu"}
    assert len(ssd.system.connections) == 2
    pairs = {(c.startElement, c.startConnector, c.endElement, c.endConnector) for c in ssd.system.connections}
    assert pairs == {("motor", "speed", "linkage", "crank_speed"),
                     ("linkage", "crank_torque_mean", "motor", "load_torque")}
    units = {u.name: u for u in ssd.units}
    v = units["V"]
    assert (v.kg, v.m, v.s, v.A, v.rad) == (1, 2, -3, -1, 0)
    nm = units["N.m"]
    assert (nm.kg, nm.m, nm.s, nm.A, nm.rad) == (1, 2, -2, 0, 0)
    w = units["rad/s"]
    assert (w.kg, w.m, w.s, w.rad) == (0, 0, -1, 1)
    assert set(units) >= {"1", "m", "rad", "A", "kg", "Pa", "kg/m3"}
    # fmpy sees the inline bindings too
    motor_sets = components["motor"].parameterBindings[0].parameterValues
    assert [(p.name, p.type, float(p.value)) for p in motor_sets[0].parameters] == [("voltage", "Real", 24.0)]


@pytest.mark.parametrize("path", SSVS, ids=lambda p: p.stem)
def test_fmpy_read_ssv_agrees_with_ours(path):
    from fmpy.ssp.ssd import read_ssv

    theirs = {p.name: (p.type, p.value) for p in read_ssv(str(path), validate=True).parameters}
    ours = m.read_ssv(path)
    assert set(theirs) == set(ours)
    for name, p in ours.items():
        assert theirs[name][0] == p.type
        assert type(p.value)(theirs[name][1]) == p.value


# ------------------------------------------------------------------ reader ----

def test_read_system_from_the_ssd():
    s = m.read_system(SSD)
    assert s.name == "LinkageDrive" and s.system_name == "LinkageDrive"
    assert {n: c.source for n, c in s.components.items()} == {
        "motor": "resources/DcMotor.fmu", "linkage": "resources/ElasticLinkage.fmu"}
    assert [(k.start, k.end) for k in s.connections] == [
        ("motor.speed", "linkage.crank_speed"), ("linkage.crank_torque_mean", "motor.load_torque")]
    assert (s.start_time, s.stop_time) == (0.0, 2.0)
    assert s.master == m.MasterSettings(step_size=5e-4, algorithm="GaussSeidel", order=("motor", "linkage"))
    assert s.osp_step_size == s.master.step_size
    linkage = s.components["linkage"].parameters
    assert linkage["damping_model"] == m.Parameter("damping_model", "Integer", 1)
    assert linkage["damping_reading"].value == 0 and type(linkage["damping_reading"].value) is int
    assert linkage["axial_force_stiffening"] == m.Parameter("axial_force_stiffening", "Boolean", True)
    assert linkage["rocker_height"] == m.Parameter("rocker_height", "Real", 0.002, "m")
    assert linkage["coupler_youngs_modulus"].value == 2.06e11
    assert s.components["motor"].parameters["voltage"] == m.Parameter("voltage", "Real", 24.0, "V")
    assert s.units["V"] == {"kg": 1, "m": 2, "s": -3, "A": -1, "K": 0, "mol": 0, "cd": 0, "rad": 0,
                            "factor": 1.0, "offset": 0.0}



def test_ssd_couples_like_the_harness():
    """The SSD loads the motor with the step-mean torque, as harness.motor_linkage does (the
    end-of-step crank_torque is a sample that aliases: docs/fmi.md)."""
    from harness.motor_linkage import CONNECTIONS

    s = m.read_system(SSD)
    assert sorted(f"{k.start} -> {k.end}" for k in s.connections) == sorted(CONNECTIONS)

def test_connectors_exist_in_the_interface_with_kind_and_unit():
    s = m.read_system(SSD)
    for c in s.components.values():
        for k in c.connectors:
            assert k.name in INTERFACE[c.name], f"{c.name}.{k.name} is not in the FMU interface"
            assert (k.kind, k.unit) == INTERFACE[c.name][k.name], f"{c.name}.{k.name}"
            assert k.type == "Real"
    # every output and input of the interface is exposed, except the voltage:
    # it is a start value (README), not a connector
    for name, kinds in INTERFACE.items():
        exposed = {k.name for k in s.components[name].connectors}
        assert set(kinds) - exposed == ({"voltage"} if name == "motor" else set())


def test_bound_names_exist_in_the_interface():
    s = m.read_system(SSD)
    assert set(s.components["motor"].parameters) == {"voltage"}
    assert set(s.components["linkage"].parameters) <= LINKAGE_PARAMETERS
    for path in SSVS:
        for name in m.read_ssv(path):
            component, variable = m.split_name(name)
            if path.stem == "motor_flywheel":  # the flywheel explicit masters (libcosim) need
                assert (component, variable) == ("motor", "flywheel_inertia"), name
            else:
                assert component == "linkage" and variable in LINKAGE_PARAMETERS, name


def test_ssd_linkage_bindings_are_the_physics_defaults():
    """The SSD states Table 4 as the model's defaults: they must agree."""
    defaults = fourbar.FourBarParameters()
    for name, p in m.read_system(SSD).components["linkage"].parameters.items():
        assert getattr(defaults, name) == p.value, name


def test_bound_voltage_drives_the_crank_near_200_rpm():
    """The SSD's supply voltage is the motor's nominal one: at no load it turns
    the crank at 200 rpm (linkdamp.motor's design target)."""
    voltage = m.read_system(SSD).components["motor"].parameters["voltage"].value
    crank_speed = motor.no_load_crank_speed(motor.DcMotorParameters(), voltage)
    assert math.isclose(crank_speed, 200 * 2 * math.pi / 60, rel_tol=1e-3)


@pytest.mark.parametrize("stem, name, value", [
    ("rocker_h1p5", "linkage.rocker_height", 0.0015),
    ("rocker_h2p0", "linkage.rocker_height", 0.002),
    ("rocker_h2p5", "linkage.rocker_height", 0.0025),
    ("damping_linear", "linkage.damping_model", 0),
    ("damping_parabolic", "linkage.damping_model", 1),
    ("damping_exponential", "linkage.damping_model", 2),
    ("damping_identified", "linkage.damping_model", 3),
])
def test_parameter_set_values(stem, name, value):
    params = m.read_ssv(SSP_DIR / "parameters" / f"{stem}.ssv")
    assert list(params) == [name]
    p = params[name]
    assert p.value == value and type(p.value) is type(value)
    assert p.type == ("Real" if isinstance(value, float) else "Integer")
    assert p.unit == ("m" if isinstance(value, float) else None)
    if p.unit:
        assert m.read_ssv_units(SSP_DIR / "parameters" / f"{stem}.ssv")["m"]["m"] == 1


def test_apply_parameter_set_overrides_only_what_it_names():
    s = m.read_system(SSD)
    merged = m.apply_parameter_set(s, m.read_ssv(SSP_DIR / "parameters" / "rocker_h2p5.ssv"))
    merged = m.apply_parameter_set(merged, m.read_ssv(SSP_DIR / "parameters" / "damping_linear.ssv"))
    values = merged.parameter_values()
    assert values["linkage.rocker_height"] == 0.0025
    assert values["linkage.damping_model"] == 0
    unchanged = {k: v for k, v in s.parameter_values().items()
                 if k not in ("linkage.rocker_height", "linkage.damping_model")}
    assert {k: values[k] for k in unchanged} == unchanged
    # the original is untouched
    assert s.components["linkage"].parameters["rocker_height"].value == 0.002


def test_apply_parameter_set_adds_a_parameter_the_ssd_does_not_bind():
    s = m.read_system(SSD)
    extra = {"linkage.internal_step": m.Parameter("linkage.internal_step", "Real", 1e-4, "s")}
    merged = m.apply_parameter_set(s, extra)
    assert merged.components["linkage"].parameters["internal_step"].value == 1e-4


@pytest.mark.parametrize("name, message", [
    ("rocker_height", "component.variable"),
    ("crank.rocker_height", "component must be one of"),
    (".rocker_height", "component.variable"),
])
def test_apply_parameter_set_refuses_unqualified_or_unknown_names(name, message):
    s = m.read_system(SSD)
    with pytest.raises(m.SspFormatError, match=message):
        m.apply_parameter_set(s, {name: m.Parameter(name, "Real", 0.002, "m")})


# ------------------------------------------------------- negative: corrupt ----

def _corrupt(text: str, old: str, new: str) -> etree._Element:
    assert old in text
    return etree.fromstring(text.replace(old, new, 1).encode())


def test_a_corrupted_ssd_fails_validation():
    text = SSD.read_text().replace("ssd:Connections>", "ssd:Wires>")  # opening and closing tag
    problems = m.schema_problems(etree.fromstring(text.encode()), "ssd")
    assert problems and any("Wires" in p for p in problems)


@pytest.mark.parametrize("old, new, expected", [
    ('kind="input"', 'kind="sideways"', "kind"),                 # not an SSP connector kind
    ('<ssc:Real unit="rad/s"/>', '<ssc:Float unit="rad/s"/>', "Float"),   # no such type
    ('version="1.0"\n    name="LinkageDrive"', 'name="LinkageDrive"', "version"),  # required attribute
    ('<ssv:Real value="24.0" unit="V"/>', '<ssv:Real value="twenty-four" unit="V"/>', "twenty-four"),
    ('<ssv:Integer value="1"/>', '<ssv:Integer value="1.5"/>', "1.5"),
])
def test_corrupted_ssd_variants_fail_validation(old, new, expected):
    problems = m.schema_problems(_corrupt(SSD.read_text(), old, new), "ssd")
    assert any(expected in p for p in problems), problems


def test_a_corrupted_ssv_fails_validation():
    text = (SSP_DIR / "parameters" / "rocker_h2p5.ssv").read_text()
    problems = m.schema_problems(_corrupt(text, '<ssv:Real value="0.0025"', '<ssv:Double value="0.0025"'), "ssv")
    assert problems and any("Double" in p for p in problems)


def test_fmpy_rejects_the_corrupted_ssd_too(tmp_path):
    from fmpy.ssp.ssd import read_ssd

    bad = SSD.read_text().replace("<ssd:Elements>", "<ssd:Elements><ssd:Bogus/>", 1)
    with pytest.raises(Exception, match="Failed to validate"):
        read_ssd(str(_ssd_only_ssp(tmp_path, bad.encode())), validate=True)


def test_wrong_namespace_prefix_is_reported():
    text = SSD.read_text().replace("xmlns:ssc=", "xmlns:common=").replace("ssc:", "common:")
    root = etree.fromstring(text.encode())
    assert m.schema_problems(root, "ssd") == []   # valid XML Schema-wise ...
    assert m.prefix_problems(root)                # ... but libcosim would not read it


def test_undefined_unit_and_unqualified_ssv_name_are_reported(tmp_path):
    ssd = tmp_path / "SystemStructure.ssd"
    ssd.write_text(SSD.read_text().replace('<ssc:Real unit="rad/s"/>', '<ssc:Real unit="rpm"/>', 1))
    ssv = tmp_path / "bad.ssv"
    ssv.write_text((SSP_DIR / "parameters" / "rocker_h2p5.ssv").read_text()
                   .replace('name="linkage.rocker_height"', 'name="rocker_height"')
                   .replace('name="rocker_h2p5"', 'name="bad"'))
    problems = m.source_problems(ssd, [ssv])
    assert any("'rpm' is not defined" in p for p in problems), problems
    assert any("bad.ssv" in p and "component.variable" in p for p in problems), problems


def test_master_annotation_is_checked(tmp_path):
    ssd = tmp_path / "SystemStructure.ssd"
    ssd.write_text(SSD.read_text().replace('baseStepSize="5e-4"', 'baseStepSize="1e-3"'))
    assert any("OSP baseStepSize" in p for p in m.source_problems(ssd))
    ssd.write_text(SSD.read_text().replace('algorithm="GaussSeidel"', 'algorithm="Newton"'))
    assert any("algorithm must be one of" in p for p in m.source_problems(ssd))


def test_connections_to_system_connectors_are_refused(tmp_path):
    ssd = tmp_path / "SystemStructure.ssd"
    ssd.write_text(SSD.read_text().replace('startElement="motor" startConnector="speed"', 'startConnector="speed"'))
    with pytest.raises(m.SspFormatError, match="system connectors"):
        m.read_system(ssd)


def test_pack_ssp_refuses_without_the_fmus(tmp_path):
    out = tmp_path / "LinkageDrive.ssp"
    with pytest.raises(pack.SspPackError) as info:
        pack.pack_ssp(tmp_path / "no_fmus_here", out)
    assert any("DcMotor.fmu not found" in p for p in info.value.problems)
    assert any("ElasticLinkage.fmu not found" in p for p in info.value.problems)
    assert not out.exists()


def test_pack_ssp_refuses_invalid_sources(tmp_path):
    ssp_dir = tmp_path / "ssp"
    shutil.copytree(SSP_DIR, ssp_dir)
    (ssp_dir / "SystemStructure.ssd").write_text(
        SSD.read_text().replace("<ssd:Connections>", "<ssd:Connections><ssd:Wire/>", 1))
    with pytest.raises(pack.SspPackError, match="Wire"):
        pack.pack_ssp(tmp_path, tmp_path / "x.ssp", ssp_dir)


# ------------------------------------------------- with the built FMUs ------

@pytest.fixture(scope="session")
def fmu_folder(fmu_dir):
    """Folder holding DcMotor.fmu and ElasticLinkage.fmu (the session fixture fmu_dir builds them)."""
    folder = Path(fmu_dir)
    missing = [n for n in FMU_NAMES if not (folder / n).is_file()]
    if missing:
        pytest.fail(f"fixture fmu_dir ({folder}) lacks {missing}")
    return folder


@pytest.fixture(scope="session")
def packed_ssp(fmu_folder, tmp_path_factory):
    return pack.pack_ssp(fmu_folder, tmp_path_factory.mktemp("ssp") / "LinkageDrive.ssp")


def test_ssd_and_ssvs_match_the_fmu_interfaces(fmu_folder):
    assert pack.pack_problems(fmu_folder) == []


def test_packed_ssp_layout_and_validity(packed_ssp):
    with zipfile.ZipFile(packed_ssp) as zf:
        names = zf.namelist()
    assert names[0] == "SystemStructure.ssd"
    assert set(names) == {"SystemStructure.ssd", "resources/DcMotor.fmu", "resources/ElasticLinkage.fmu",
                          *(f"resources/{p.name}" for p in SSVS)}
    assert m.validate_ssp(packed_ssp) == []
    from fmpy.ssp.ssd import read_ssd
    assert len(read_ssd(str(packed_ssp)).system.connections) == 2
    s = m.read_system(packed_ssp)
    assert s == m.read_system(SSD)
    assert m.read_ssv(packed_ssp, "resources/rocker_h2p5.ssv")["linkage.rocker_height"].value == 0.0025


def test_packing_is_reproducible(fmu_folder, packed_ssp, tmp_path):
    again = pack.pack_ssp(fmu_folder, tmp_path / "again.ssp")
    assert again.read_bytes() == packed_ssp.read_bytes()


def test_libcosim_runs_the_ssp(packed_ssp):
    """libcosim cannot iterate: its fixed-step Jacobi master couples the motor as specified (no
    flywheel) explicitly, and the linkage refuses a step within 20 ms (the state diverges); with
    the motor_flywheel set (0.15 kg.m²) laid over it runs."""
    step = 5e-4
    observe = ["motor.speed", "motor.current", "linkage.crank_torque", "linkage.rocker_mid_strain"]
    with pytest.raises(m.LibcosimError, match="linkage"):
        m.libcosim_run(packed_ssp, step_size=step, stop_time=40 * step, observe=observe)
    flywheel = m.read_ssv(packed_ssp, "resources/motor_flywheel.ssv")
    assert flywheel["motor.flywheel_inertia"].value == 0.15
    r = m.libcosim_run(packed_ssp, step_size=step, stop_time=20 * step, observe=observe, parameter_set=flywheel)
    assert r.dtype.names == ("time", *observe)
    assert len(r) == 20
    assert all(math.isclose(t, (k + 1) * step, rel_tol=1e-12) for k, t in enumerate(r["time"]))
    for name in observe:
        assert np.all(np.isfinite(r[name])), name
    assert r["motor.speed"][-1] > 0.0  # the bound supply voltage drives the motor


def test_libcosim_applies_a_parameter_set(packed_ssp):
    """libcosim_run raises if any binding did not arrive; a set is laid over the SSD."""
    ps = m.read_ssv(packed_ssp, "resources/rocker_h2p5.ssv") | m.read_ssv(packed_ssp, "resources/damping_linear.ssv")
    r = m.libcosim_run(packed_ssp, step_size=5e-4, stop_time=5e-3,
                       observe=["linkage.rocker_mid_strain"], parameter_set=ps)
    assert np.all(np.isfinite(r["linkage.rocker_mid_strain"]))


def test_libcosim_reports_a_binding_it_ignored(packed_ssp, tmp_path):
    bad = tmp_path / "bad.ssp"
    with zipfile.ZipFile(packed_ssp) as src, zipfile.ZipFile(bad, "w") as dst:
        for n in src.namelist():
            data = src.read(n)
            if n == "SystemStructure.ssd":
                data = data.replace(b'name="lumped_mass"', b'name="lumped_mass_typo"')
            dst.writestr(n, data)
    with pytest.raises(m.LibcosimError, match="lumped_mass_typo"):
        m.libcosim_run(bad, step_size=5e-4, stop_time=1e-3, observe=["motor.speed"])


def test_libcosim_reports_a_refused_parameter(packed_ssp):
    bad = {"linkage.rocker_height": m.Parameter("linkage.rocker_height", "Real", -0.002, "m")}
    with pytest.raises(m.LibcosimError):
        m.libcosim_run(packed_ssp, step_size=5e-4, stop_time=1e-3, observe=["motor.speed"], parameter_set=bad)
