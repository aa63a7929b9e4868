"""The compiled step of the reduced four-bar (linkdamp.fourbar.kernel, _reduced_kernel.c) against its
Python reference (ReducedIntegrator.step / ReducedFourBarModel.outputs with kernel=False): the same
arithmetic up to the order of summation, so the states and outputs agree to ~1e-12 relative over a
run, with the same number of passes per step; the configurations it does not cover, an unavailable
library and a failing step fall back to the Python code with its messages. (The fast default
against the paper's algorithm, the full model with iteration="exponential": test_reduced_fourbar.py,
which runs the compiled step since it is the default.)"""
from __future__ import annotations

import logging
import math
import os

import numpy as np
import pytest

from linkdamp.fourbar import FourBarParameters
from linkdamp.fourbar import kernel as K
from linkdamp.fourbar.reduced import ReducedFourBarModel, ReducedIntegrator
from linkdamp.kinematics import CrankMotion

RPM = 2.0 * math.pi / 60.0

pytestmark = pytest.mark.skipif(K.load_library() is None, reason="no compiled kernel (no C compiler?)")


def ramp(t: float) -> float:
    """Crank speed [rad/s]: quintic ramp 0 -> 200 rpm over 0.3 s, then constant."""
    s = min(t / 0.3, 1.0)
    return 200.0 * RPM * s ** 3 * (10.0 - 15.0 * s + 6.0 * s * s)


def run_pair(params, steps: int, dt: float, iteration: str = "forcing", r: int = 16, condense_above=None):
    """Both paths from the same states (each step from the compiled path's state): largest differences
    of z and of each output (with the rocker's strain amplitude) relative to their largest magnitude
    over the run, and the pass counts and exponentials of both."""
    compiled, python = (ReducedFourBarModel(params, r, kernel=k, condense_above=condense_above) for k in (True, False))
    assert compiled._kernel is not None and python._kernel is None
    ic, ip = ReducedIntegrator(compiled, iteration=iteration), ReducedIntegrator(python, iteration=iteration)
    z = compiled.quasi_static_state(0.0, CrankMotion(0.0, 0.0, 0.0, 0.0))
    theta, prev = 0.0, None
    zs, outs, passes_c, passes_p = [], [], [], []
    for k in range(steps):
        t = k * dt
        w = ramp(t)
        al = 0.0 if prev is None else (w - prev) / dt
        motion = CrankMotion(t, theta, w, al)
        sc, sp = ic.step(z, t, dt, motion), ip.step(z, t, dt, motion)
        assert sc.converged and sp.converged, (sc.message, sp.message)
        passes_c.append(sc.passes)
        passes_p.append(sp.passes)
        oc, op = compiled.outputs(t + dt, sc.z, motion), python.outputs(t + dt, sc.z, motion)
        assert list(oc) == list(op)
        zs.append((sc.z, sp.z))
        outs.append([(oc[key], op[key]) for key in op]
                    + [(compiled.rocker_strain_amplitude_at(t + dt, sc.z, motion),
                        python.rocker_strain_amplitude_at(t + dt, sc.z, motion))])
        z = sc.z
        theta += w * dt + 0.5 * al * dt * dt
        prev = w
    zs, outs = np.array(zs), np.array(outs)                 # (steps, 2, 2 r), (steps, 12, 2)
    dz = np.max(np.abs(zs[:, 0] - zs[:, 1])) / np.max(np.abs(zs[:, 1]))
    dout = np.max(np.max(np.abs(outs[:, :, 0] - outs[:, :, 1]), axis=0)
                  / np.maximum(np.max(np.abs(outs[:, :, 1]), axis=0), 1e-300))
    return float(dz), float(dout), passes_c, passes_p, ic.exponentials, ip.exponentials


@pytest.mark.parametrize("iteration", ["forcing", "exponential"])
def test_compiled_step_equals_the_python_step_over_the_ramp(iteration):
    """Default model (parabolic law, amplitude reading, kinetostatic geometric stiffness), the ramp and
    constant speed after it, dt 2 ms."""
    dz, dout, pc, pp, ec, ep = run_pair(FourBarParameters(), 250, 2e-3, iteration)
    assert dz <= 2e-12 and dout <= 1e-13, (dz, dout)
    assert pc == pp and ec == ep
    assert max(pc) >= 3          # state-dependent: several passes, the pass logic is exercised


@pytest.mark.parametrize("settings", [dict(damping_model=0), dict(damping_model=2), dict(damping_model=3),
                                      dict(damping_reading=1), dict(axial_force_stiffening=False),
                                      dict(omega=600.0), dict(rocker_height=0.0015, elements_per_link=2)],
                         ids=["linear", "exponential", "identified", "instantaneous", "no-stiffening",
                              "fixed-omega", "2-elements"])
def test_compiled_step_equals_the_python_step_for_each_option(settings):
    r = 8 if settings.get("elements_per_link") == 2 else 16
    dz, dout, pc, pp, ec, ep = run_pair(FourBarParameters(**settings), 60, 2e-3, r=r)
    assert dz <= 2e-12 and dout <= 1e-13, (dz, dout)
    assert pc == pp and ec == ep
    if settings.get("damping_model") == 0:
        assert set(pc) == {1}     # constant loss factor: a linear system, one pass


@pytest.mark.parametrize("iteration", ["forcing", "exponential"])
def test_compiled_step_equals_the_python_step_with_several_squarings(iteration):
    """dt 8 ms: more squarings (j = 6) than the compiled Gamma applies as repeated products, so it forms
    some Phi_k by squarings and repeats the last one (_reduced_kernel.c: phi_levels), against Python's
    Gamma formed by all the squarings."""
    model = ReducedFourBarModel(FourBarParameters(), 16)
    integ = ReducedIntegrator(model)
    M, C, K, _ = integ._matrices(4e-3, np.zeros(32), CrankMotion(0.0, 0.0, ramp(0.3), 0.0))
    A = (integ._state_matrix(M, C, K)[0] * integ._scale(integ._state_matrix(M, C, K)[0])) * 8e-3
    assert math.frexp(float(np.abs(A).sum(axis=1).max()) + 8e-3)[1] >= 5
    dz, dout, pc, pp, ec, ep = run_pair(FourBarParameters(), 40, 8e-3, iteration)
    assert dz <= 2e-12 and dout <= 1e-13, (dz, dout)
    assert pc == pp and ec == ep


def test_only_the_elements_at_the_joint_b_turn():
    """The structure the compiled geometry skips: only the joint B's translations turn with the links
    (ElasticLink's global node), so the elements' geometric stiffness has rotating parts (ab != 00) at the
    element next to B alone, and the rocker's damping is S^T diag(d) S / omega, the per-Gauss-point
    matrices of Eq. (10) in the strains S of the angle."""
    model = ReducedFourBarModel(FourBarParameters(), 16)
    N, r = model.n_el, model.n_dof
    turns = np.any(model._TG.reshape(2, N, 9, r * r)[:, :, 1:] != 0.0, axis=(2, 3))
    assert turns.tolist() == [[False] * (N - 1) + [True]] * 2
    lk, g = model.rocker, model._geometry_at(1.3, 20.0, 10.0)
    B = np.einsum("i,ian->an", g.a_r, model._P[1])                # B(phi4) Phi of the rocker
    gl = np.random.default_rng(5).uniform(0.01, 0.05, (N, lk.c_unit.shape[1]))
    per_point = np.einsum("ej,ejmn->mn", gl, lk.c_unit)
    wa, wb = model._damping_weights
    d = np.concatenate(((gl * wa).sum(axis=1), (gl * wb).ravel()))
    exact = B.T @ per_point @ B
    assert np.abs((g.S.T * d) @ g.S - exact).max() <= 1e-12 * np.abs(exact).max()


@pytest.mark.parametrize("elements, r", [(4, 1), (4, 3), (4, 4), (8, 6), (8, 8)])
def test_small_bases_run_compiled_as_in_python(elements, r):
    """Small bases (reduced_basis_size 1 ... 8 is an FMU parameter): the outputs' 3 r (3 + N) + 4 features
    outgrow the room of the state matrix (4 r^2) there, and the workspace holds the larger (before, the
    compiled outputs were off by up to 0.7 % at r <= 4, 4 elements per link)."""
    dz, dout, pc, pp, ec, ep = run_pair(FourBarParameters(elements_per_link=elements), 40, 2e-3, r=r)
    assert dz <= 2e-12 and dout <= 1e-13, (dz, dout)
    assert pc == pp and ec == ep


@pytest.mark.parametrize("iteration", ["forcing", "exponential"])
@pytest.mark.parametrize("condense_above, condensed", [(400.0, 11), (5000.0, 5)])
def test_compiled_condensed_step_equals_the_python_step(iteration, condense_above, condensed):
    """Static condensation (ReducedFourBarModel(condense_above=...)): the compiled step of the slow
    coordinates and the condensed ones set from them, against the Python step, over the ramp."""
    dz, dout, pc, pp, ec, ep = run_pair(FourBarParameters(), 250, 2e-3, iteration, condense_above=condense_above)
    assert ReducedFourBarModel(condense_above=condense_above).condensed == condensed
    assert dz <= 2e-12 and dout <= 1e-13, (dz, dout)
    assert pc == pp and ec == ep
    assert max(pc) >= 3


def test_configurations_the_kernel_does_not_cover_run_the_python_step():
    model = ReducedFourBarModel(axial_force="elastic")
    assert model._kernel is None and "elastic" in K.unsupported(model)
    with pytest.raises(RuntimeError, match="not available: axial_force='elastic'"):
        ReducedFourBarModel(axial_force="elastic", kernel=True)
    with pytest.raises(ValueError, match="kernel must be None"):
        ReducedFourBarModel(kernel="yes")


def test_without_the_library_the_model_says_so_and_runs_python(monkeypatch, caplog):
    saved = list(K._LIBRARY)
    monkeypatch.setenv(K.ENV_VAR, "python")
    K._LIBRARY[:] = []
    try:
        with caplog.at_level(logging.INFO, logger="linkdamp"):
            model = ReducedFourBarModel()
        assert model._kernel is None
        assert any("kernel is not used (LINKDAMP_KERNEL=python)" in rec.getMessage() for rec in caplog.records)
        with pytest.raises(RuntimeError, match="not available: LINKDAMP_KERNEL=python"):
            ReducedFourBarModel(kernel=True)
    finally:
        K._LIBRARY[:] = saved


def test_a_failing_compiled_step_is_retaken_in_python_with_its_message():
    compiled, python = ReducedFourBarModel(kernel=True), ReducedFourBarModel(kernel=False)
    ic, ip = ReducedIntegrator(compiled), ReducedIntegrator(python)
    motion = CrankMotion(0.0, 0.0, 20.0, 0.0)
    z = compiled.quasi_static_state(0.0, motion)
    ic.step(z, 0.0, 1e-3, motion)
    ic.step(z, 0.0, 1e-3, motion)
    assert ic._compiled is not None          # the compiled path is active from here on
    bad = z.copy()
    bad[3] = np.nan
    for integ in (ic, ip):
        with pytest.raises(ValueError, match="z0 must be finite"):
            integ.step(bad, 0.0, 1e-3, motion)
    with pytest.raises(ValueError, match=r"dt must be > 0 \[s\], got -0.001"):
        ic.step(z, 0.0, -1e-3, motion)
    # a state far beyond small strains: the loss factor's extrapolation is still > 0, the step runs;
    # non-finite results come back as the Python step's message
    huge = z * 1e300
    rc, rp = ic.step(huge, 0.0, 1e-3, motion), ip.step(huge, 0.0, 1e-3, motion)
    assert rc.converged == rp.converged and rc.message == rp.message
    with pytest.raises(ValueError, match="strain amplitude must be finite"):
        compiled.outputs(0.0, bad, motion)


def test_the_compiled_step_is_a_pure_function_of_its_arguments():
    """An integrator that stepped elsewhere before and a fresh one (a restored FMU state) give the same
    bits from the same (z0, t0, dt, motion): the first step runs compiled too."""
    model = ReducedFourBarModel(kernel=True)
    used, fresh = ReducedIntegrator(model), ReducedIntegrator(model)
    m0 = CrankMotion(0.0, 0.0, 5.0, 0.0)
    z = model.quasi_static_state(0.0, m0)
    for k in range(3):
        z = used.step(z, k * 1e-3, 1e-3, m0).z
    motion = CrankMotion(3e-3, 0.015, 12.0, 40.0)
    a, b = used.step(z, 3e-3, 1e-3, motion), fresh.step(z, 3e-3, 1e-3, motion)
    assert fresh._compiled is not None
    assert np.array_equal(a.z, b.z) and a.passes == b.passes


def test_the_angle_cache_gives_the_bits_of_computing_again():
    """The crank angle's part of the matrices is kept for the last few angles (a step's midpoint and end,
    the previous step's end): the outputs and steps from a warm cache, from a cleared one and from a
    fresh model are the same bits, and the cache holds the angles of the last step."""
    model = ReducedFourBarModel(kernel=True, condense_above=400.0)
    assert model.condensed
    integ = ReducedIntegrator(model)
    motion = CrankMotion(0.0, 0.2, 15.0, 30.0)
    z = model.quasi_static_state(0.0, motion)
    z = integ.step(z, 0.0, 2e-3, motion).z
    z1 = integ.step(z, 2e-3, 2e-3, motion).z
    keep = model._kernel._keep["keep"]
    size = (keep.size - 1) // 3
    angles = {keep[1 + i * size] for i in range(3)}
    assert {motion.state(4e-3)[0], motion.state(3e-3)[0]} <= angles     # the end and the midpoint
    warm = model.outputs(4e-3, z1, motion)
    keep[:] = np.nan                                                   # forget them: computed again
    assert model.outputs(4e-3, z1, motion) == warm
    fresh = ReducedFourBarModel(kernel=True, condense_above=400.0)
    assert fresh.outputs(4e-3, z1, motion) == warm
    keep[:] = np.nan
    assert np.array_equal(ReducedIntegrator(model).step(z, 2e-3, 2e-3, motion).z, z1)
    assert model.outputs(3e-3, z1, motion) != warm


@pytest.mark.parametrize("condense_above", [None, 400.0])
def test_the_step_with_its_torque_and_outputs_in_one_call_equals_the_separate_calls(condense_above):
    """ReducedIntegrator.step_with_torque (one compiled call, ldk_advance): the step, its step-mean crank
    torque (step_mean_crank_torque) and at the last internal step the outputs and the rocker's strain
    amplitude at t_out, bit for bit those of the separate calls, along the ramp at 1 ms; without the
    kernel the step and torque are the Python ones and the outputs are left to the caller."""
    from linkdamp.fourbar.outputs import step_mean_crank_torque

    fused_model, ref_model, python = (ReducedFourBarModel(kernel=k, condense_above=condense_above)
                                      for k in (True, True, False))
    fused, ref, ip = ReducedIntegrator(fused_model), ReducedIntegrator(ref_model), ReducedIntegrator(python)
    z = fused_model.quasi_static_state(0.0, CrankMotion(0.0, 0.0, 0.0, 0.0))
    theta, prev, dt, compiled_outputs = 0.0, None, 1e-3, 0
    for k in range(120):
        t = k * dt
        w = ramp(t)
        al = 0.0 if prev is None else (w - prev) / dt
        motion = CrankMotion(t, theta, w, al)
        t_out = t + dt if k % 2 else None
        step, torque, extra = fused.step_with_torque(z, t, dt, motion, t_out)
        expected = ref.step(z, t, dt, motion)
        assert step.converged and np.array_equal(step.z, expected.z) and step.passes == expected.passes
        assert step.message == expected.message
        assert torque == step_mean_crank_torque(ref_model, t, dt, z, expected.z, motion)
        if t_out is None or k == 0:      # the first step sets the compiled path up: no outputs yet
            assert extra is None
        else:
            compiled_outputs += 1
            assert list(extra[:11]) == list(ref_model.outputs(t_out, expected.z, motion).values())
            exact = ref_model.rocker_strain_amplitude(motion.state(t_out)[0], expected.z, "instantaneous")
            assert abs(extra[11] - exact) <= 1e-13 * exact
            assert extra[12] == pytest.approx(np.linalg.norm(expected.z[:ref_model.n_dof]), rel=1e-14)
        ps, pt, pe = ip.step_with_torque(z, t, dt, motion, t_out)
        assert pe is None and np.allclose(ps.z, step.z, rtol=0, atol=1e-11 * np.max(np.abs(step.z)))
        assert pt == pytest.approx(torque, rel=1e-11, abs=1e-12)
        z, theta, prev = step.z, theta + w * dt + 0.5 * al * dt * dt, w
    assert compiled_outputs > 50


def test_every_fmu_ships_the_compiled_kernel_of_its_source(fmu_paths):
    """The library beside the bundled package, named by the hash of the bundled C source and the compiler's
    options: an FMU needs no compiler at run time, and the package stays identical in every FMU."""
    import hashlib
    import zipfile

    for path in fmu_paths.values():
        with zipfile.ZipFile(path) as z:
            source = z.read("resources/linkdamp/fourbar/_reduced_kernel.c")
            recipe = " ".join(K.CFLAGS) + (" | " + " ".join(K.AVX2_FLAGS) if K._x86_64() else "")
            name = f"_reduced_kernel-{hashlib.sha256(source + recipe.encode()).hexdigest()[:16]}.so"
            assert name == K.library_name(source)
            assert f"resources/linkdamp/fourbar/{name}" in z.namelist(), path.name
            assert source == K.SOURCE.read_bytes()


def _same_bits_along_ramp(model, ia, ib, n: int, dt: float = 1e-3):
    """n steps of the ramp at dt from the model's quasi-static start, each taken by both integrators from the
    same state (the FMU's crank motion: the speed sampled, its slope the last step's): their states, passes,
    step-mean torques and outputs the same bits at every step; the last step_with_torque result of ia."""
    z = model.quasi_static_state(0.0, CrankMotion(0.0, 0.0, 0.0, 0.0))
    theta, prev = 0.0, None
    for k in range(n):
        t = k * dt
        w = ramp(t)
        al = 0.0 if prev is None else (w - prev) / dt
        motion = CrankMotion(t, theta, w, al)
        a, b = (i.step_with_torque(z, t, dt, motion, t + dt) for i in (ia, ib))
        assert np.array_equal(a[0].z, b[0].z) and a[0].passes == b[0].passes
        assert a[1] == b[1] and a[2] == b[2]
        z, theta, prev = a[0].z, theta + w * dt + 0.5 * al * dt * dt, w
    return a


def test_the_build_without_vector_extensions_gives_the_same_bits(tmp_path):
    """The kernel's pairs of doubles (the GNU C vector extensions, one register for two lanes) and the
    portable pairs of scalars (LDK_SCALAR_PAIRS, the compilers without them) are each element's own
    multiply and add in the same order: the steps, step-mean torques and outputs of both builds are the
    same bits along the ramp at 1 ms, condensed and not (the vectorized products, solves and
    factorizations all run there)."""
    import ctypes

    try:
        scalar = K.declare(ctypes.CDLL(str(K.compile_library(tmp_path, ("LDK_SCALAR_PAIRS",)))))
    except RuntimeError as exc:      # no compiler: the FMUs' library is the only build
        pytest.skip(str(exc))
    for condense_above in (None, 1000.0):
        vector_model, scalar_model = (ReducedFourBarModel(kernel=True, condense_above=condense_above)
                                      for _ in range(2))
        scalar_model._kernel = K.ReducedKernel(scalar_model, scalar)
        iv, isc = ReducedIntegrator(vector_model, iteration="forcing"), ReducedIntegrator(scalar_model,
                                                                                          iteration="forcing")
        a = _same_bits_along_ramp(vector_model, iv, isc, 150)
        assert isc._compiled[0].lib is scalar and a[2] is not None


def test_the_avx2_variant_gives_the_sse2_bits():
    """On x86-64 the library carries the kernel twice, as CFLAGS build it and with AVX2_FLAGS (no fused
    multiply-add): where the processor has AVX2 the loaded library calls the second, and both give the same
    bits: the steps (exponentials new and reused), step-mean torques and outputs along the ramp at 1 ms,
    condensed and not, with and without the exponential's reuse."""
    lib = K.load_library()
    if lib is None or not lib._has("ldk_advance" + K.AVX2_SUFFIX):
        pytest.skip("the library has no AVX2 variant (not x86-64, or no objcopy)")
    sse2 = K.declare(K.KernelLibrary(lib._name, avx2=False))
    avx2 = K.declare(K.KernelLibrary(lib._name, avx2=True))
    assert not sse2.avx2 and avx2.avx2 == bool(lib.ldk_cpu_avx2())
    if not avx2.avx2:
        pytest.skip("this processor has no AVX2")
    assert lib.avx2 or os.environ.get(K.ENV_VAR, "").lower() == "sse2"
    for condense_above, reuse in ((None, 0.0), (1000.0, 0.0), (1000.0, 7e-3)):
        models = [ReducedFourBarModel(kernel=True, condense_above=condense_above) for _ in range(2)]
        for model, variant in zip(models, (sse2, avx2)):
            model._kernel = K.ReducedKernel(model, variant)
        ia, ib = (ReducedIntegrator(model, iteration="forcing", exponential_reuse=reuse) for model in models)
        a = _same_bits_along_ramp(models[0], ia, ib, 200)
        assert ib._compiled[0].lib is avx2 and ia._compiled[0].lib is sse2 and a[2] is not None


def test_the_compiled_step_result_is_a_step_result():
    """The compiled step's StepResult (built without the frozen dataclass's __init__) equals the one its
    constructor makes from the same fields and stays frozen."""
    import dataclasses

    from linkdamp.integrator import StepResult

    model = ReducedFourBarModel(kernel=True)
    integ = ReducedIntegrator(model)
    motion = CrankMotion(0.0, 0.1, 10.0, 20.0)
    z = model.quasi_static_state(0.0, motion)
    integ.step(z, 0.0, 1e-3, motion)
    step, _, _ = integ.step_with_torque(z, 1e-3, 1e-3, motion, 2e-3)
    assert type(step) is StepResult and step.converged
    assert step == StepResult(step.z, step.passes, True, step.change, f"converged in {step.passes} passes")
    assert dataclasses.astuple(step)[1:] == (step.passes, True, step.change, step.message)
    with pytest.raises(dataclasses.FrozenInstanceError):
        step.passes = 0
