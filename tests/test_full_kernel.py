"""The full lumped plant's compiled dynamics (crank_slider.full_kernel) against Pinocchio.

Each compiled quantity is checked against an independent computation of the
same thing: the mass matrix against Pinocchio's CRBA, the LTL factor by
rebuilding M, the constrained inverse mass against the dense Schur
complement of Pinocchio's M and closure Jacobian, the right-hand side and
the modal Jacobian against PlantODE's Pinocchio path (``constraintDynamics``,
proximal solver), the signals against simulate's Pinocchio path. States are
deflected, off-closure and with random rates (seeded); tolerances and their
reasons are stated at each assertion.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from crank_slider import CrankSlider, ElasticSpec, EngineParameters
from crank_slider import _pin as P
from crank_slider import tree_kernel as tk
from crank_slider.dynamics import Forcing, PlantODE
from crank_slider.full_kernel import FullKernelUnavailable, full_kernel
from crank_slider.gas import WiebeDieselPressure

W = 150.0


@pytest.fixture(scope="module")
def plant():
    return CrankSlider(EngineParameters.default())


#: other lumpings of the same engine (ElasticSpec: sub-elements per crank member and rod
#: shank): 30 and 74 joints against the default's 52
OTHER_SPECS = [ElasticSpec(crank_segments=1, rod_segments=2),
               ElasticSpec(crank_segments=3, rod_segments=4)]


def _state(plant, theta, seed, scale=2e-4, project=False):
    """A deflected state, off the closures unless ``project``, with random rates."""
    rng = np.random.default_rng(seed)
    q, v = plant.assemble(theta, W)
    q[plant.elastic_joint_indices] += rng.normal(scale=scale,
                                                size=plant.elastic_joint_indices.size)
    if project:
        q = plant.project_position(q)
    v = v + rng.normal(scale=1.0, size=plant.nv)
    return q, v


def _forcing(plant, load=0.0):
    return Forcing(WiebeDieselPressure.for_engine(plant.params), plant.params.crankcase_pressure,
                   load, True)


def test_mass_matrix_and_ltl_factor_against_pinocchio(plant):
    # CRBA from world-frame composite inertias against Pinocchio's crba: the
    # same matrix by another implementation, equal to round-off (1e-12 of
    # max |M|; measured 8e-16). The LTL factor left in work.Mz rebuilds M on
    # the tree's sparsity (L[i, j] only for j = i or an ancestor of i): L^T L
    # = M to 1e-12 of max |M| (round-off of a 52-row factorisation)
    kern = full_kernel(plant)
    parent = kern.tree.parent
    mask = np.eye(plant.nv, dtype=bool)
    for i in range(plant.nv):
        j = parent[i]
        while j >= 0:
            mask[i, j] = True
            j = parent[j]
    for theta, seed in ((0.3, 1), (2.2, 2), (4.9, 3)):
        q, _ = _state(plant, theta, seed)
        m_ref = P.mass_matrix(plant.model, plant.data, q)
        m = kern.mass_matrix(q)
        assert np.max(np.abs(m - m_ref)) <= 1e-12 * np.max(np.abs(m_ref))
        kern.constrained_inverse_mass(q)  # factorises M(q) into work.Mz
        lo = np.where(mask, kern.work.Mz, 0.0)
        assert np.max(np.abs(lo.T @ lo - m_ref)) <= 1e-12 * np.max(np.abs(m_ref))


def test_constrained_inverse_mass_against_dense_schur(plant):
    # A from the LTL factor and the 6-row Schur complement against
    # CrankSlider.constrained_inverse_mass (scipy Cholesky of Pinocchio's M,
    # dense Schur complement): two factorisations of a matrix with
    # condition ~1e9, so 1e-9 of max |A| (measured 3e-12 to 8e-12)
    kern = full_kernel(plant)
    for theta, seed in ((0.0, 4), (1.1, 5), (math.pi, 6)):
        q, _ = _state(plant, theta, seed, project=True)
        a_ref = plant.constrained_inverse_mass(q)
        a = kern.constrained_inverse_mass(q)
        assert np.max(np.abs(a - a_ref)) <= 1e-9 * np.max(np.abs(a_ref))


@pytest.mark.parametrize("load", [0.0, 31.0])
@pytest.mark.parametrize("kernel", ["full_rhs", "full_rhs_dense"])
def test_rhs_against_constraint_dynamics(plant, load, kernel):
    # the compiled right-hand side against PlantODE's Pinocchio path at
    # off-closure states (the Baumgarte terms active): dq/dt = v exactly;
    # accelerations within 1e-10 of max |a| (Pinocchio's proximal solver
    # stops at accuracy 1e-12 with mu = 1e-9: measured 6e-12 to 1.7e-11);
    # the powers within 1e-12 of their size (the same force kernels on the
    # same station kinematics, measured 0). full_rhs_dense is the kernel before
    # the compact factor, kept as the benchmark's baseline: checked the same way
    ode_k = PlantODE(plant, _forcing(plant, load))
    ode_k._fk_rhs = ode_k.full_kernel._k[kernel]
    ode_p = PlantODE(plant, _forcing(plant, load), use_full_kernel=False)
    assert ode_k.full_kernel is not None and ode_k.full_kernel_reason is None
    assert ode_p.full_kernel is None
    nq, nv = plant.nq, plant.nv
    for theta, seed in ((0.3, 7), (2.0, 8), (4.0, 9), (11.0, 10)):
        q, v = _state(plant, theta, seed)
        y = np.concatenate([q, v, np.zeros(ode_k.nw)])
        dk, dp = ode_k(0.01, y), ode_p(0.01, y)
        assert np.array_equal(dk[:nq], v)
        a_k, a_p = dk[nq:nq + nv], dp[nq:nq + nv]
        assert np.max(np.abs(a_k - a_p)) <= 1e-10 * np.max(np.abs(a_p))
        assert np.max(np.abs(dk[nq + nv:] - dp[nq + nv:])) <= 1e-12 * max(
            1.0, np.max(np.abs(dp[nq + nv:])))
        # the closure residual the step projection reads is the state's own
        assert ode_k.full_kernel.closure_error() == pytest.approx(
            np.max(np.abs(plant.closure_residual(q))), rel=1e-9)


def test_modal_jacobian_against_pinocchio_path(plant):
    # the compiled modal Jacobian (exact A) against PlantODE.jac's Pinocchio
    # KKT inverse, which carries its regularisation mu = 1e-9 (2.9e-11 of max
    # |A|, test_fullspeed): 1e-9 of the Jacobian's largest entry (measured 5e-11)
    ode_k = PlantODE(plant, _forcing(plant))
    ode_p = PlantODE(plant, _forcing(plant), use_full_kernel=False)
    for theta, seed in ((0.7, 11), (3.5, 12)):
        q, v = _state(plant, theta, seed, project=True)
        y = np.concatenate([q, v, np.zeros(ode_k.nw)])
        jk, jp = ode_k.jac(0.0, y), ode_p.jac(0.0, y)
        assert jk.shape == jp.shape == (ode_k.n, ode_k.n)
        assert np.max(np.abs(jk - jp)) <= 1e-9 * np.max(np.abs(jp))


def test_signals_against_the_pinocchio_path(plant):
    # every signal of the compiled one-call path against simulate's
    # per-sample Pinocchio path on a short run's own samples: within 1e-9 of
    # max(1, the signal's size) (the accelerations differ by the proximal
    # solver's accuracy, ~1e-11 relative; measured below 1.6e-9 absolute on
    # y3_ddot, whose scale is ~1e2 rad/s^2). solver_iterations is the
    # proximal solver's count on the Pinocchio path and 0 on the kernel's
    # (a direct solve): left out on purpose
    from crank_slider.simulate import _resolve_gas, _signals, simulate

    r = simulate(plant, (0.0, math.radians(30.0) / W), theta_dot0=W, load=20.0)
    assert r.success
    gas = _resolve_gas(plant, "default")
    args = (plant, r.t, r.q, r.v, gas, plant.params.crankcase_pressure, None, 20.0, True)
    ref = _signals(*args, kernel=False)
    fast = _signals(*args)
    assert set(fast) == set(ref)
    assert np.all(fast["solver_iterations"] == 0)
    for k, val in ref.items():
        if k == "solver_iterations":
            continue
        scale = max(1.0, float(np.max(np.abs(val))))
        assert np.max(np.abs(fast[k] - val)) <= 1e-9 * scale, k


def test_python_forcing_keeps_the_pinocchio_path(plant):
    # a user's gas callable does not compile: PlantODE says why and runs
    # Pinocchio's path (no kernel); the reduced and rigid plants never get one
    ode = PlantODE(plant, Forcing(lambda th: 1e5, 0.0, 0.0, True))
    assert ode.full_kernel is None and "callable" in ode.full_kernel_reason
    rigid = CrankSlider(EngineParameters.default(), elastic=False)
    assert PlantODE(rigid, Forcing(None, 0.0, 0.0, False)).full_kernel is None
    with pytest.raises(FullKernelUnavailable, match="full lumped elastic"):
        full_kernel(rigid)


def test_two_plant_odes_of_one_plant_in_two_threads(plant):
    # The compiled kernels release the GIL and write their scratch into the
    # kernel's buffers: two PlantODEs of one plant (two threads, a threaded Dask
    # worker) must not share them. Each thread's right-hand sides must equal,
    # bit for bit, what the same PlantODE computed alone before (the same code
    # on the same inputs: any difference is another thread's scratch). Before
    # the per-PlantODE copy this failed within a few hundred calls (spurious
    # "singular mass or closure matrix").
    import threading

    f = _forcing(plant, 10.0)
    odes = [PlantODE(plant, f), PlantODE(plant, f)]
    assert all(o.full_kernel is not None for o in odes)
    assert odes[0].full_kernel.fb is not odes[1].full_kernel.fb
    ys = []
    for i, th in enumerate((0.5, 2.5)):
        q, v = _state(plant, th, seed=40 + i)
        ys.append(np.concatenate([q, v, np.zeros(9)]))
    ref = [odes[i](0.01, ys[i]) for i in range(2)]
    bad = [0, 0]
    errors: list[BaseException] = []

    def work(i):
        try:
            for _ in range(1500):
                if not np.array_equal(odes[i](0.01, ys[i]), ref[i]):
                    bad[i] += 1
        except BaseException as exc:  # noqa: BLE001 - reported below
            errors.append(exc)

    threads = [threading.Thread(target=work, args=(i,)) for i in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors, errors
    assert bad == [0, 0]


def _light_pass(kern, q, v):
    """tree_pass_full on the kernel's tree with no active columns (as full_rhs runs it);
    returns the work it wrote."""
    nj = kern.nj
    zeros = np.zeros(nj, dtype=np.int64)
    light = kern.tree._replace(tnz_n=zeros, act_n=zeros)
    w = tk.new_work(kern.tree)
    kern._k["tree_pass_full"](light, q, v, w, kern.anc, kern.depth)
    return w


@pytest.mark.parametrize("seed", [20, 21, 22])
def test_light_tree_pass_against_tree_pass_and_pinocchio(plant, seed):
    # tree_pass_full writes G and jz from the motion subspaces instead of the
    # per-body Jacobians: the same sums as tree_pass on the identity tree (which
    # test_tree_kernel checks against Pinocchio), so equal to round-off of the
    # contraction choices (1e-14 of each quantity's size; measured 0); G against
    # Pinocchio's frame Jacobians (plant.closure_jacobian) and jz against
    # station_kinematics within 1e-10 of their largest entry (other algebra over
    # chains of up to 44 joints, round-off ~1e-15 per operation)
    kern = full_kernel(plant)
    q, v = _state(plant, 1.0 + seed, seed)
    w = _light_pass(kern, q, v)
    ref = tk.new_work(kern.tree)
    tk.tree_pass(kern.tree, q, v, ref)
    for name in ("G", "jz", "res", "Gv", "gamma", "ang", "w_st", "S", "V", "A", "cw", "Icw"):
        a, b = getattr(w, name), getattr(ref, name)
        assert np.max(np.abs(a - b)) <= 1e-14 * max(np.max(np.abs(b)), 1e-300), name
    g_pin = plant.closure_jacobian(q)
    assert np.max(np.abs(w.G - g_pin)) <= 1e-10 * np.max(np.abs(g_pin))
    jz_pin = plant.station_kinematics(q).jz
    assert np.max(np.abs(w.jz - jz_pin)) <= 1e-10 * np.max(np.abs(jz_pin))
    # G against central differences of Pinocchio's closure residual along a seeded
    # direction, on a closed state (where the frame rotation's derivative drops out):
    # truncation ~h^2 times the third derivative (~1e-12 relative) and round-off
    # ~1e-16 / h = 1e-10 relative for h = 1e-6, so 1e-7 of |G d|
    qc = plant.project_position(q)
    w = _light_pass(kern, qc, v)
    d = np.random.default_rng(seed).normal(size=plant.nv)
    h = 1e-6
    fd = (plant.closure_residual(qc + h * d) - plant.closure_residual(qc - h * d)) / (2 * h)
    assert np.max(np.abs(w.G @ d - fd)) <= 1e-7 * np.max(np.abs(fd))


@pytest.mark.parametrize("spec", OTHER_SPECS,
                         ids=lambda s: f"crank{s.crank_segments}-rod{s.rod_segments}")
def test_other_lumpings_against_constraint_dynamics(spec):
    # the compiled right-hand side serves any tree of one-DOF joints: the same
    # Pinocchio comparison as test_rhs_against_constraint_dynamics on the engine
    # lumped with another number of joints. Accelerations: two backward-stable
    # solves of one KKT system differ by at most ~2 cond(K) eps of max |a| (first
    # order), the bound used here; Pinocchio's proximal settings do not enter
    # (accuracy 1e-14, mu 1e-12, 200 iterations give the same result to the bit).
    # Measured with the corrected crank: 1.7e-12 (30 joints, cond 1.5e7), 1.1e-10
    # (71 joints, cond 2.4e8, bound 1.0e-7); a fixed 1e-10 was missed at 71 joints.
    # Its mass matrix against Pinocchio's
    # crba (1e-12 of max |M|, round-off), the compact LTL factor rebuilding it
    # (1e-12), the constrained inverse mass against the dense Schur complement
    # (1e-9 of max |A|: two factorisations at condition ~1e9)
    other = CrankSlider(EngineParameters.default(), spec=spec)
    assert other.nv != 52
    ode_k = PlantODE(other, _forcing(other, 20.0))
    ode_p = PlantODE(other, _forcing(other, 20.0), use_full_kernel=False)
    kern = ode_k.full_kernel
    assert kern is not None and kern.nj == other.nv
    nq, nv = other.nq, other.nv
    for theta, seed in ((0.4, 30), (3.0, 31)):
        q, v = _state(other, theta, seed)
        y = np.concatenate([q, v, np.zeros(ode_k.nw)])
        dk, dp = ode_k(0.01, y), ode_p(0.01, y)
        a_k, a_p = dk[nq:nq + nv], dp[nq:nq + nv]
        m_ref = P.mass_matrix(other.model, other.data, q)
        g = other.closure_jacobian(q)
        kkt = np.block([[m_ref, g.T], [g, np.zeros((g.shape[0], g.shape[0]))]])
        bound = 2.0 * np.linalg.cond(kkt) * np.finfo(float).eps
        assert np.max(np.abs(a_k - a_p)) <= bound * np.max(np.abs(a_p))
        assert np.max(np.abs(kern.mass_matrix(q) - m_ref)) <= 1e-12 * np.max(np.abs(m_ref))
        qc = other.project_position(q)
        a_ref = other.constrained_inverse_mass(qc)
        a = kern.constrained_inverse_mass(qc)
        assert np.max(np.abs(a - a_ref)) <= 1e-9 * np.max(np.abs(a_ref))
        lo = np.tril(kern.work.Mz)  # the factor, zero off the tree sparsity
        m_c = P.mass_matrix(other.model, other.data, qc)
        assert np.max(np.abs(lo.T @ lo - m_c)) <= 1e-12 * np.max(np.abs(m_c))


@pytest.mark.parametrize("load", [0.0, 31.0])
def test_compact_signals_equal_the_dense_path(plant, load):
    # the signals on the right-hand side's compact path (full_signals: light tree
    # pass, compact LTL factor, stations' rows jz) against the previous path
    # (signals_at on the dense factor and the per-body Jacobians) at deflected,
    # off-closure states with random rates (seeded): the same equations solved by
    # two factorisations of M (condition ~1e9). Both are backward stable, so
    # their forward difference is bounded by rounding times the condition (~2e-7)
    # in the worst case; measured 2.1e-11 of max(1, the signal's size) (y2_ddot;
    # theta_ddot 6.5e-13, the rest below 3e-14): the bound 1e-9 keeps a 50-fold
    # margin for other states and platforms, as the test against Pinocchio above
    from crank_slider.reduced_kernel import _compiled_forcing

    kern = full_kernel(plant).copy()
    cf = _compiled_forcing(plant, _forcing(plant, load))
    states = [_state(plant, th, s) for th, s in ((0.2, 31), (1.9, 32), (3.3, 33), (5.0, 34),
                                                 (9.0, 35))]
    q = np.array([s[0] for s in states])
    v = np.array([s[1] for s in states])
    t = np.linspace(0.0, 0.02, len(states))
    new = kern.signals(cf, t, q, v)
    old = kern.signals(cf, t, q, v, dense=True)
    assert set(new) == set(old)
    for k, val in old.items():
        scale = max(1.0, float(np.max(np.abs(val))))
        assert np.max(np.abs(new[k] - val)) <= 1e-9 * scale, k
    # the accelerations behind them are the right-hand side's at each state: theta_ddot
    # is p_theta . a with a from full_rhs (the same kernels on the same state), so
    # the two differ only by the order of that dot product's sum: within its
    # rounding bound 2 nj eps sum |p_i a_i| (the terms cancel ~1e2 to 1; seen 6e-8
    # on 2.8e4 rad/s^2)
    ode = PlantODE(plant, _forcing(plant, load))
    nq = plant.nq
    eps = np.finfo(float).eps
    for i in range(len(states)):
        dy = ode(t[i], np.concatenate([q[i], v[i], np.zeros(ode.nw)]))
        p, a = kern.tree.pth_q, dy[nq:2 * nq]
        bound = 2 * nq * eps * float(np.sum(np.abs(p * a)))
        assert abs(new["theta_ddot"][i] - float(p @ a)) <= bound


def test_compiled_projection_against_project_position(plant):
    # FullKernel.project (compiled Newton on the dependent joints, then G v = 0)
    # against CrankSlider.project_position / project_velocity (Pinocchio's
    # residual and Jacobian, numpy solves) from deflected off-closure states: the
    # same Newton iteration to 1e-14 m, so positions within 1e-12 rad / m (a few
    # Newton rounding steps of the 1e-14 m residual through a Jacobian of order
    # 0.1 m; measured 5.5e-17), velocities within 1e-12 of max |v| (one solve with
    # the dependent block, condition ~1e3, times a few eps; measured 1.9e-16); the
    # result on the closures to 1e-13 m, works kept; None where the residual is
    # within the tolerance
    kern = full_kernel(plant).copy()
    nj = plant.nq
    for theta, seed in ((0.4, 41), (2.5, 42), (4.4, 43)):
        q, v = _state(plant, theta, seed)
        y = np.concatenate([q, v, np.arange(9.0)])
        res0 = float(np.max(np.abs(plant.closure_residual(q))))
        assert res0 > 1e-6  # really off the closures
        out = kern.project(y, 1e-10)
        q_ref = plant.project_position(q)
        v_ref = plant.project_velocity(q_ref, v)
        assert np.max(np.abs(out[:nj] - q_ref)) <= 1e-12
        assert np.max(np.abs(out[nj:2 * nj] - v_ref)) <= 1e-12 * np.max(np.abs(v_ref))
        assert np.max(np.abs(plant.closure_residual(out[:nj]))) <= 1e-13
        assert np.array_equal(out[2 * nj:], np.arange(9.0))
        assert kern.project(y, 2 * res0) is None
        assert kern.project(out, 1e-10) is None
