"""The compiled kernel (vbi_ros.model.kernel, behind Simulation) against the straightforward
per-step numpy implementation of the same equations (bench/reference_solver.py).

Both implement one algorithm (Newmark constants, contact switching and sub-stepping, the
iteration criterion eq. 5.8 with relaxation); they differ in the linear algebra (Woodbury
update of a pre-inverted constant block, own LU, axpy products vs LAPACK/BLAS) and in the
nominal step using settings.dt exactly where the reference carries the rounding of
t1 - t0 (a few ulp of t). Both are roundoff, ~1e-15 relative per step; accumulated over the
runs here they stay below 1e-10 (measured 1e-12 .. 6e-11 on the rig crossing); the issue's
bound is 1e-9 relative on the histories, which is what is asserted. Contact sets, iteration
counts and sub-step counts must be identical: a roundoff difference can only flip them at an
exact tie, which these cases do not have.

Every vehicle kind (moving force, harmonic force, sprung mass, rigid car, a follower), with
and without contact loss, coupled and iterative. Runs are kept short: the reference costs
~0.3 ms per step.
"""
import dataclasses
import os
import subprocess
import sys

import numpy as np
import pytest

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
sys.path.insert(0, os.path.join(ROOT, "bench"))

from reference_solver import ReferenceSimulation  # noqa: E402

from vbi_ros.model.analytic_beam import simply_supported_basis  # noqa: E402
from vbi_ros.model.fe_beam import fe_modal_basis  # noqa: E402
from vbi_ros.model.solver import ConvergenceError, Simulation, SolverSettings  # noqa: E402
from vbi_ros.model.structure import PointSpring, Structure, simply_supported  # noqa: E402
from vbi_ros.model.vehicles import ConstantAcceleration, Vehicle, VehicleSet  # noqa: E402

TOL = 1e-9
FIELDS = ("t", "q", "qd", "qdd", "z", "zd", "contact_force", "axle_x")
L, EI, RHOA = 4.5, 63000.0, 20.245


def rel(a, b):
    a, b = np.asarray(a, float), np.asarray(b, float)
    if b.size == 0:
        return 0.0
    scale = np.max(np.abs(b))
    return float(np.max(np.abs(a - b)) / scale) if scale > 0 else float(np.max(np.abs(a - b)))


def assert_same(res, ref):
    assert res.q.shape == ref.q.shape and res.z.shape == ref.z.shape
    for f in FIELDS:
        assert rel(getattr(res, f), getattr(ref, f)) <= TOL, (f, rel(getattr(res, f), getattr(ref, f)))
    assert np.array_equal(res.contact, ref.contact)
    assert np.array_equal(res.iterations, ref.iterations)
    assert np.array_equal(res.substeps, ref.substeps)
    assert [f.name for f in dataclasses.fields(res)] == [f.name for f in dataclasses.fields(ref)]


@pytest.fixture(scope="module")
def ss3():
    return simply_supported_basis(simply_supported(L, EI, RHOA), 3)


@pytest.fixture(scope="module")
def rig2():
    """Two rig spans with actuator springs, masses and dampers (dense damping matrix)."""
    st = Structure(spans=(0.9, 0.9), EI=237.7, rhoA=2.942,
                   point_springs=(PointSpring(0.45, 8548.0, 0.0673, 1.487),
                                  PointSpring(1.35, 8548.0, 0.0673, 1.487)))
    return fe_modal_basis(st, 6, elements_per_span=8, zeta=0.01)


def both(basis, vehicles, settings, v0=None, t_end=None):
    """Kernel and reference runs from the same (optionally perturbed) initial state."""
    out = []
    for cls in (Simulation, ReferenceSimulation):
        sim = cls(basis, VehicleSet(vehicles), settings)
        if v0 is not None:
            v = sim.state.v.copy()
            v[:len(v0)] = v0
            sim.state = dataclasses.replace(sim.state, v=v)
        out.append(sim.run(t_end))
    return out


V_CR = L * (np.pi / L) ** 2 * np.sqrt(EI / RHOA) / np.pi


@pytest.mark.parametrize("scheme", ["coupled", "iterative"])
def test_kernel_equals_reference_forces(ss3, scheme):
    """Moving constant force and moving harmonic force (DOF-less axles), accelerating."""
    vehicles = [Vehicle("force", magnitude=800.0, motion=ConstantAcceleration(0.0, 0.4 * V_CR, 2.0)),
                Vehicle("harmonic_force", magnitude=300.0, amplitude=150.0, frequency=7.3, phase=0.4,
                        motion=ConstantAcceleration(-0.5, 0.3 * V_CR, 0.0, 0.05))]
    res, ref = both(ss3, vehicles, SolverSettings(dt=1e-3, scheme=scheme, t_end=0.35))
    assert_same(res, ref)


@pytest.mark.parametrize("scheme", ["coupled", "iterative"])
@pytest.mark.parametrize("contact_loss", [True, False])
def test_kernel_equals_reference_sprung_mass_separating(ss3, scheme, contact_loss):
    """A sprung mass on a beam released with a first-mode velocity: with contact loss on it
    separates and re-attaches (sub-steps); with it off the force goes negative."""
    m = 2.0
    w1 = float(ss3.omega[0])
    veh = [Vehicle("sprung_mass", mass=m, stiffness=m * (5 * w1) ** 2,
                   motion=ConstantAcceleration(0.0, 0.3 * V_CR))]
    res, ref = both(ss3, veh, SolverSettings(dt=5e-4, scheme=scheme, contact_loss=contact_loss,
                                             tolerance=1e-10), v0=[2.0, 0.0, 0.0], t_end=0.3)
    assert_same(res, ref)
    if contact_loss:
        assert (~res.contact).any() and res.substeps.sum() >= 2
        assert np.all(res.contact_force >= -1e-9)
    else:
        assert res.contact.all() and res.contact_force.min() < -1.0


@pytest.mark.parametrize("scheme", ["coupled", "iterative"])
@pytest.mark.parametrize("contact_loss", [True, False])
def test_kernel_equals_reference_connected_rigid_cars(rig2, scheme, contact_loss):
    """Two connected rig cars (a leader and a follower: four axles, four DOFs) on a damped
    two-span FE beam, released with a structural velocity strong enough to lift wheels."""
    lead = Vehicle("rigid_car", mass=4.335, stiffness=2e5, pitch_inertia=0.012, wheelbase=0.126,
                   motion=ConstantAcceleration(-0.063, 2.51, -0.051))
    foll = Vehicle("rigid_car", mass=4.207, stiffness=2e5, pitch_inertia=0.012, wheelbase=0.126,
                   follows=0, gap=0.126)
    res, ref = both(rig2, [lead, foll], SolverSettings(dt=5e-4, scheme=scheme, contact_loss=contact_loss),
                    v0=[0.35, -0.2, 0.1], t_end=0.25)
    assert_same(res, ref)
    if contact_loss:
        assert (~res.contact).any()


def test_kernel_step_api_equals_reference_with_given_positions(rig2):
    """The live predictor's use: step(dt, x_ref) with positions per step, an odd dt on some
    steps (the non-nominal path), and a state replaced between steps."""
    car = Vehicle("rigid_car", mass=4.335, stiffness=2e5, pitch_inertia=0.012, wheelbase=0.126,
                  motion=ConstantAcceleration(-0.063, 1.0))
    sims = [cls(rig2, VehicleSet([car]), SolverSettings(dt=5e-4)) for cls in (Simulation, ReferenceSimulation)]
    x = -0.063
    for k in range(400):
        dt = 5e-4 if k % 7 else 3.1e-4
        x += 1.7 * dt
        states = [s.step(dt, np.array([x])) for s in sims]
        if k == 150:
            for s in sims:
                v = s.state.v.copy()
                v[0] += 0.4
                s.state = dataclasses.replace(s.state, v=v)
        for f in ("y", "v", "a"):
            assert rel(getattr(states[0], f), getattr(states[1], f)) <= TOL
        assert np.array_equal(states[0].contact, states[1].contact)
        assert states[0].t == pytest.approx(states[1].t, abs=1e-15)
        assert sims[0].iterations_last == sims[1].iterations_last
        assert sims[0].substeps_last == sims[1].substeps_last
        # forces relative to the axle's static load (21 N), like the histories' scale
        assert np.max(np.abs(sims[0].contact_forces() - sims[1].contact_forces())) <= TOL * 21.3


def test_kernel_rig_crossing_equals_reference():
    """The benchmark case itself: the rig scenario (one car, 8 FE modes, 4 spans), first 0.6 s
    of the crossing (the whole crossing is compared by bench/bench_kernel.py)."""
    from vbi_ros.model import parse_scenario
    from vbi_ros.model.scenario import example_scenario
    sc = parse_scenario(example_scenario())
    basis = sc.basis()
    st = dataclasses.replace(sc.settings, t_end=0.6)
    res, ref = both(basis, sc.vehicles, st)
    assert_same(res, ref)


def test_kernel_convergence_error_like_reference(ss3):
    """Same failure, same place: the iterative scheme with a cap of 1 iteration."""
    veh = [Vehicle("sprung_mass", mass=2.0, stiffness=2e5, motion=ConstantAcceleration(0.5, 10.0))]
    msgs = []
    for cls in (Simulation, ReferenceSimulation):
        sim = cls(ss3, VehicleSet(veh), SolverSettings(dt=1e-3, scheme="iterative", max_iterations=1))
        with pytest.raises(ConvergenceError) as ei:
            sim.run(t_end=0.05)
        msgs.append((str(ei.value), sim.state.t))
    assert msgs[0] == msgs[1]


def test_kernel_runs_without_numba():
    """Where numba is missing the same kernel functions run uncompiled (numba hidden from the
    import system in a subprocess): same results as the reference, on a short run."""
    code = r"""
import sys
sys.modules["numba"] = None          # import numba -> ImportError
sys.path.insert(0, %r)
import numpy as np
from vbi_ros.model import kernel
assert not kernel.HAVE_NUMBA
from reference_solver import ReferenceSimulation
from vbi_ros.model.analytic_beam import simply_supported_basis
from vbi_ros.model.solver import Simulation, SolverSettings
from vbi_ros.model.structure import simply_supported
from vbi_ros.model.vehicles import ConstantAcceleration, Vehicle, VehicleSet
import dataclasses
b = simply_supported_basis(simply_supported(4.5, 63000.0, 20.245), 3)
out = []
for scheme in ("coupled", "iterative"):
    for cls in (Simulation, ReferenceSimulation):
        veh = Vehicle("sprung_mass", mass=2.0, stiffness=2.0 * (5 * b.omega[0]) ** 2, motion=ConstantAcceleration(0.0, 0.3 * 4.5 * b.omega[0] / np.pi))
        sim = cls(b, VehicleSet([veh]), SolverSettings(dt=5e-4, scheme=scheme))
        v = sim.state.v.copy(); v[0] = 2.0
        sim.state = dataclasses.replace(sim.state, v=v)
        out.append(sim.run(t_end=0.12))
    a, r = out[-2], out[-1]
    assert (~r.contact).any()
    assert np.array_equal(a.contact, r.contact)
    for f in ("q", "z", "contact_force"):
        e = np.max(np.abs(getattr(a, f) - getattr(r, f))) / np.max(np.abs(getattr(r, f)))
        assert e < 1e-9, (scheme, f, e)
print("ok")
""" % os.path.join(ROOT, "bench")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert p.returncode == 0, p.stderr[-3000:]
    assert p.stdout.strip().endswith("ok")
