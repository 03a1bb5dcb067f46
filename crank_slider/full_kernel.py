"""The full lumped elastic plant's right-hand side, modal Jacobian and signals, compiled.

One state's dynamics of the full plant (every joint its own coordinate, the
two closures kept by Baumgarte-stabilised constraint rows, as Pinocchio's
``constraintDynamics`` solves them in :meth:`CrankSlider.accelerations`) in
O(n) tree passes plus a 6-row Schur solve:

1. :func:`crank_slider.tree_kernel.tree_pass` (kinematics, velocities, bias
   accelerations, closure residual e, Jacobian G, G v and drift gamma, the
   stations) and :func:`~crank_slider.tree_kernel.nle_joint` (RNEA with
   gravity: h);
2. the applied forces tau (springs, damping, gas, load, friction and their
   powers) by :func:`crank_slider.force_kernels.plant_forces`;
3. the joint-space mass matrix M by the composite-rigid-body algorithm
   (:func:`crba`, world-frame composite inertias summed up the parent
   array) and its tree-sparse factorisation M = L^T L (:func:`ltl`,
   Featherstone, *Rigid Body Dynamics Algorithms* (2008) sec. 6.5: L has
   the sparsity of M, the ancestors of each joint);
4. the closure's Schur solve (:func:`full_accelerations`)

       M a - G^T lambda = tau - h,   G a = -gamma - Kd G v - Kp e,

   with Y = L^-T [G^T | tau - h], (Y_G^T Y_G) lambda = b - Y_G^T y_f and
   a = L^-1 (y_f + Y_G lambda) (Kp, Kd the plant's Baumgarte gains).

:func:`full_rhs` runs these steps in their lighter form: :func:`tree_pass_full`
(the tree pass without the per-body Jacobians J T, 52 x 6 x 52 numbers a call
for the identity basis: G and the stations' rows come from the motion
subspaces of the joints on each frame's path), and
:func:`full_accelerations_compact` (CRBA and LTL on a compact layout, each
joint's row over its ancestors root first, so each elimination step is a dense
rank-1 update of prefixes; the 3 nc + 1 right-hand sides of the Schur solve in
one sweep, the closure columns only on the joints of the closure frames'
paths). Same equations, results equal to round-off; :func:`full_rhs_dense`
keeps the previous kernel (the benchmark's baseline, tested as full_rhs is).

The modal Jacobian of :meth:`PlantODE.jac` (da/dq = -A K, da/dv = -A C, A =
M^-1 - M^-1 G^T (G M^-1 G^T)^-1 G M^-1 the constrained inverse mass) comes
from the same factorisation (:func:`full_jac`, in this module's own loops: no
BLAS or LAPACK call, so no BLAS thread, inside the Radau loop). The output
signals of ``simulate`` come from :func:`full_signals`: per sample the
right-hand side's own passes (:func:`tree_pass_full`, ``plant_forces``,
``nle_joint``, :func:`full_accelerations_compact`) and the reduced plant's
one-row signal algebra (:func:`crank_slider.reduced_kernel.signal_row`, its
station accelerations from the stations' rows jz: :func:`_station_acc_jz`), for
all samples in one call. The previous path
(:func:`crank_slider.reduced_kernel.signals_at` compiled with the dense
:func:`full_accelerations` in place of the reduced KKT solve, 79 us a sample)
stays as ``FullKernel.signals(..., dense=True)``, the benchmark's baseline.
:func:`full_project` moves a state onto the closures (the Newton and
velocity steps of ``CrankSlider.project_position`` / ``project_velocity``,
compiled: :func:`crank_slider.tree_kernel.project_state`), the step projection
of :class:`~crank_slider.integrators.CompiledRadau`.

Calls from Python are cheap: numba unboxes each array argument (about 0.5 us
each; the 60 arrays of ``TreeArrays`` + ``TreeWork`` cost ~29 us a call), so
:class:`FullKernel` packs them once per plant into one float64 and one int64
buffer and a header of offsets and shapes, and the kernels rebuild the named
tuples as views inside numba (:func:`_trees`).

Units: SI (rad, m, s, kg, N, N m, Pa) throughout.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from . import force_kernels as fk
from .force_kernels import plant_forces  # replaced by the compiled one in kernels()
from .reduced_kernel import signal_row  # replaced by its jz copy in kernels()
from .tree_kernel import (
    TreeArrays,
    TreeWork,
    _gauss_solve,
    export_tree,
    new_work,
    nle_joint,
    project_state,
    tree_pass,
)

if TYPE_CHECKING:  # pragma: no cover
    from .force_kernels import CompiledForcing
    from .plant import CrankSlider

__all__ = ["FullKernel", "full_kernel", "kernels", "crba", "ltl", "full_accelerations",
           "full_rhs", "full_jac", "FullKernelUnavailable", "crba_compact", "ltl_compact",
           "full_accelerations_compact", "tree_pass_full", "full_rhs_dense",
           "ancestor_lists", "full_signals", "full_project"]

N_WORKS = 9  # len(dynamics.WORK_NAMES)

#: the fields of TreeArrays and TreeWork as _trees rebuilds them: (name, dtype kind, ndim);
#: FullKernel checks the exported tuples against it (a field added to either tuple must be
#: added here and in _trees)
_TREE_LAYOUT = (
    ("parent", "i", 1), ("kind", "i", 1), ("axis", "f", 2), ("pl_R", "f", 3),
    ("pl_p", "f", 2), ("pl_eye", "i", 1), ("ax_k", "i", 1), ("ax_sign", "f", 1),
    ("mass", "f", 1), ("com", "f", 2), ("inertia", "f", 3), ("massive", "i", 1),
    ("T", "f", 2), ("tnz", "i", 2), ("tnz_n", "i", 1), ("act", "i", 2), ("act_n", "i", 1),
    ("act_par", "i", 2), ("fr_joint", "i", 1), ("fr_R", "f", 3), ("fr_p", "f", 2),
    ("gravity", "f", 1), ("k_idx", "i", 1), ("k_val", "f", 1), ("Kz", "f", 2),
    ("Cz", "f", 2), ("ints", "i", 1), ("floats", "f", 1), ("dep", "i", 1), ("dep_q", "i", 1),
    ("crank_col", "i", 1), ("p_theta", "f", 1), ("p_modes", "f", 2), ("pth_q", "f", 1),
    ("pm_q", "f", 2), ("T_pinv", "f", 2))
_WORK_LAYOUT = (
    ("R", "f", 3), ("p", "f", 2), ("S", "f", 2), ("V", "f", 2), ("A", "f", 2),
    ("Jr", "f", 3), ("F", "f", 2), ("fR", "f", 3), ("fp", "f", 2), ("res", "f", 1),
    ("G", "f", 2), ("Gv", "f", 1), ("gamma", "f", 1), ("ang", "f", 1), ("w_st", "f", 1),
    ("jz", "f", 2), ("h", "f", 1), ("Mz", "f", 2), ("kkt", "f", 2), ("mom", "f", 2),
    ("q", "f", 1), ("v", "f", 1), ("cw", "f", 2), ("Icw", "f", 3))
#: what the right-hand side reads besides the trees, after them in the header:
#: the plant's force arrays (plant.force_arrays()), scratch, the joint-space
#: constrained inverse mass of the last full_jac and a zero velocity
_EXTRA_LAYOUT = (
    ("k_idx", "i", 1), ("k", "f", 1), ("c_mat", "f", 2), ("crank_idx", "i", 1),
    ("crank_w", "f", 1), ("fo", "f", 1), ("tau", "f", 1), ("acc", "f", 1), ("lam", "f", 1),
    ("a_inv", "f", 2), ("v_zero", "f", 1), ("runs", "i", 3), ("nruns", "i", 1),
    ("anc", "i", 2), ("depth", "i", 1), ("usup", "i", 2), ("no_cols", "i", 1), ("ld", "f", 1),
    ("lc", "f", 2), ("yb", "f", 2), ("sm", "f", 2), ("cm", "f", 1), ("ch", "f", 2),
    ("ci", "f", 3))
_N_TREE = len(_TREE_LAYOUT)
_N_WORK = len(_WORK_LAYOUT)
_X0 = _N_TREE + _N_WORK  # header row of the first extra


class FullKernelUnavailable(RuntimeError):
    """The compiled full-plant kernel cannot serve this plant (``reason`` says why)."""

    def __init__(self, reason: str) -> None:
        super().__init__(reason)
        self.reason = reason


# ------------------------------------------------------------ buffer views
def _a1(buf, hdr, k):
    o = hdr[k, 0]
    return buf[o:o + hdr[k, 1]]


def _a2(buf, hdr, k):
    o = hdr[k, 0]
    n0 = hdr[k, 1]
    n1 = hdr[k, 2]
    return buf[o:o + n0 * n1].reshape((n0, n1))


def _a3(buf, hdr, k):
    o = hdr[k, 0]
    n0 = hdr[k, 1]
    n1 = hdr[k, 2]
    n2 = hdr[k, 3]
    return buf[o:o + n0 * n1 * n2].reshape((n0, n1, n2))


def _trees(fb, ib, hdr):
    """(TreeArrays, TreeWork) as views of the packed buffers (_TREE_LAYOUT, _WORK_LAYOUT)."""
    return _trees_with(fb, ib, hdr, 14, 16)


def _trees_light(fb, ib, hdr):
    """(TreeArrays, TreeWork) as :func:`_trees`, with no active Jacobian columns
    (``tnz_n`` and ``act_n`` all zero, the ``no_cols`` extra): ``tree_pass`` on it
    skips the per-body Jacobians J T; :func:`tree_pass_full` fills G and jz itself."""
    return _trees_with(fb, ib, hdr, _X0 + 16, _X0 + 16)


def _trees_with(fb, ib, hdr, k_tnz_n, k_act_n):
    """:func:`_trees` with header rows ``k_tnz_n`` and ``k_act_n`` for those two fields."""
    tr = TreeArrays(
        _a1(ib, hdr, 0),
        _a1(ib, hdr, 1),
        _a2(fb, hdr, 2),
        _a3(fb, hdr, 3),
        _a2(fb, hdr, 4),
        _a1(ib, hdr, 5),
        _a1(ib, hdr, 6),
        _a1(fb, hdr, 7),
        _a1(fb, hdr, 8),
        _a2(fb, hdr, 9),
        _a3(fb, hdr, 10),
        _a1(ib, hdr, 11),
        _a2(fb, hdr, 12),
        _a2(ib, hdr, 13),
        _a1(ib, hdr, k_tnz_n),
        _a2(ib, hdr, 15),
        _a1(ib, hdr, k_act_n),
        _a2(ib, hdr, 17),
        _a1(ib, hdr, 18),
        _a3(fb, hdr, 19),
        _a2(fb, hdr, 20),
        _a1(fb, hdr, 21),
        _a1(ib, hdr, 22),
        _a1(fb, hdr, 23),
        _a2(fb, hdr, 24),
        _a2(fb, hdr, 25),
        _a1(ib, hdr, 26),
        _a1(fb, hdr, 27),
        _a1(ib, hdr, 28),
        _a1(ib, hdr, 29),
        _a1(ib, hdr, 30),
        _a1(fb, hdr, 31),
        _a2(fb, hdr, 32),
        _a1(fb, hdr, 33),
        _a2(fb, hdr, 34),
        _a2(fb, hdr, 35),
    )
    tw = TreeWork(
        _a3(fb, hdr, 36),
        _a2(fb, hdr, 37),
        _a2(fb, hdr, 38),
        _a2(fb, hdr, 39),
        _a2(fb, hdr, 40),
        _a3(fb, hdr, 41),
        _a2(fb, hdr, 42),
        _a3(fb, hdr, 43),
        _a2(fb, hdr, 44),
        _a1(fb, hdr, 45),
        _a2(fb, hdr, 46),
        _a1(fb, hdr, 47),
        _a1(fb, hdr, 48),
        _a1(fb, hdr, 49),
        _a1(fb, hdr, 50),
        _a2(fb, hdr, 51),
        _a1(fb, hdr, 52),
        _a2(fb, hdr, 53),
        _a2(fb, hdr, 54),
        _a2(fb, hdr, 55),
        _a1(fb, hdr, 56),
        _a1(fb, hdr, 57),
        _a2(fb, hdr, 58),
        _a3(fb, hdr, 59),
    )
    return tr, tw


# ------------------------------------------------------------- dynamics
def ancestor_runs(tr, runs, nruns):
    """Each joint's ancestors as runs of consecutive indices, nearest first: runs[i, r] =
    (s, e) with s <= e, every joint of (s, e] the child of the one before (so the joints
    s..e are ancestors of i and, for x in the run, x's ancestors are s..x-1 and the
    later runs). nruns[i] runs (0 for a root joint). runs (nj, >= max depth, 2)."""
    par = tr.parent
    for i in range(tr.ints[0]):
        nr = 0
        j = par[i]
        while j >= 0:
            e = j
            while j > 0 and par[j] == j - 1:
                j -= 1
            runs[i, nr, 0] = j
            runs[i, nr, 1] = e
            nr += 1
            j = par[j]
        nruns[i] = nr


def _composite_inertias(tr, w, cm, ch, ci):
    """The composite inertias at the last ``tree_pass`` in world axes, summed up the parent
    array: cm (nj,) mass (kg), ch (nj, 3) first moment m c about the world origin (kg m),
    ci (nj, 3, 3) rotational inertia about the origin (kg m^2)."""
    nj = tr.ints[0]
    for i in range(nj):
        cm[i] = 0.0
        for a in range(3):
            ch[i, a] = 0.0
            for b in range(3):
                ci[i, a, b] = 0.0
    for i in range(nj):
        if tr.massive[i]:
            m = tr.mass[i]
            cx, cy, cz = w.cw[i, 0], w.cw[i, 1], w.cw[i, 2]
            cm[i] = m
            ch[i, 0], ch[i, 1], ch[i, 2] = m * cx, m * cy, m * cz
            cc = cx * cx + cy * cy + cz * cz
            c3 = (cx, cy, cz)
            for a in range(3):
                for b in range(3):
                    ci[i, a, b] = w.Icw[i, a, b] - m * c3[a] * c3[b]
                ci[i, a, a] += m * cc
    for i in range(nj - 1, -1, -1):
        par = tr.parent[i]
        if par >= 0:
            cm[par] += cm[i]
            for a in range(3):
                ch[par, a] += ch[i, a]
                for b in range(3):
                    ci[par, a, b] += ci[i, a, b]


def _composite_force(S, i, cm, ch, ci):
    """The spatial force (l, n) at the origin of composite body i moving with S_i:
    l = m s_lin + s_ang x h, n = h x s_lin + I_o s_ang (N, N m per unit rate)."""
    s0, s1, s2, s3, s4, s5 = S[i, 0], S[i, 1], S[i, 2], S[i, 3], S[i, 4], S[i, 5]
    m = cm[i]
    h0, h1, h2 = ch[i, 0], ch[i, 1], ch[i, 2]
    l0 = m * s0 + s4 * h2 - s5 * h1
    l1 = m * s1 + s5 * h0 - s3 * h2
    l2 = m * s2 + s3 * h1 - s4 * h0
    n0 = h1 * s2 - h2 * s1 + ci[i, 0, 0] * s3 + ci[i, 0, 1] * s4 + ci[i, 0, 2] * s5
    n1 = h2 * s0 - h0 * s2 + ci[i, 1, 0] * s3 + ci[i, 1, 1] * s4 + ci[i, 1, 2] * s5
    n2 = h0 * s1 - h1 * s0 + ci[i, 2, 0] * s3 + ci[i, 2, 1] * s4 + ci[i, 2, 2] * s5
    return l0, l1, l2, n0, n1, n2


def crba(tr, w, runs, nruns, L):
    """The joint-space mass matrix M (kg m^2, kg m, kg) at the last ``tree_pass``: its
    diagonal and the entries L[i, j] for each ancestor j of joint i (the lower triangle
    on M's tree sparsity; nothing else is written). Composite-rigid-body algorithm with
    world-frame composite inertias (:func:`_composite_inertias`):
    M[i, j] = S_j . (I_c(i) S_i). runs, nruns: :func:`ancestor_runs`."""
    nj = tr.ints[0]
    cm = np.zeros(nj)
    ch = np.zeros((nj, 3))
    ci = np.zeros((nj, 3, 3))
    _composite_inertias(tr, w, cm, ch, ci)
    S = w.S
    for i in range(nj):
        l0, l1, l2, n0, n1, n2 = _composite_force(S, i, cm, ch, ci)
        L[i, i] = S[i, 0] * l0 + S[i, 1] * l1 + S[i, 2] * l2 + S[i, 3] * n0 + S[i, 4] * n1 \
            + S[i, 5] * n2
        for r in range(nruns[i]):
            for j in range(runs[i, r, 0], runs[i, r, 1] + 1):
                L[i, j] = S[j, 0] * l0 + S[j, 1] * l1 + S[j, 2] * l2 + S[j, 3] * n0 \
                    + S[j, 4] * n1 + S[j, 5] * n2


def ltl(tr, runs, nruns, L):
    """M = L^T L in place on the entries :func:`crba` wrote (Featherstone's LTL
    factorisation on the parent array: no fill-in outside each joint's ancestors; the
    inner loops over runs of consecutive ancestors). Returns 0, or k + 1 if the pivot
    of joint k is not positive."""
    nj = tr.ints[0]
    for k in range(nj - 1, -1, -1):
        d = L[k, k]
        if not d > 0.0:
            return k + 1
        d = math.sqrt(d)
        L[k, k] = d
        inv = 1.0 / d
        nr = nruns[k]
        for r in range(nr):
            for i in range(runs[k, r, 0], runs[k, r, 1] + 1):
                L[k, i] *= inv
        # L[i, j] -= L[k, i] L[k, j] for i an ancestor of k and j = i or an ancestor of i:
        # for i in run r, j in s_r..i and the later runs
        lk = L[k]
        for r in range(nr):
            s_r = runs[k, r, 0]
            for i in range(s_r, runs[k, r, 1] + 1):
                li = L[i]
                lki = lk[i]
                for j in range(s_r, i + 1):
                    li[j] -= lki * lk[j]
                for rr in range(r + 1, nr):
                    for j in range(runs[k, rr, 0], runs[k, rr, 1] + 1):
                        li[j] -= lki * lk[j]
    return 0


def _solve_lt(tr, runs, nruns, L, b):
    """b := L^-T b in place (b (nj,))."""
    for i in range(tr.ints[0] - 1, -1, -1):
        li = L[i]
        x = b[i] / li[i]
        b[i] = x
        if x != 0.0:  # a closure row's support: the ancestors of its two frames
            for r in range(nruns[i]):
                for j in range(runs[i, r, 0], runs[i, r, 1] + 1):
                    b[j] -= li[j] * x


def _solve_l(tr, runs, nruns, L, b):
    """b := L^-1 b in place (b (nj,))."""
    for i in range(tr.ints[0]):
        li = L[i]
        s = b[i]
        for r in range(nruns[i]):
            for j in range(runs[i, r, 0], runs[i, r, 1] + 1):
                s -= li[j] * b[j]
        b[i] = s / li[i]


def full_accelerations(tr, w, runs, nruns, tau, acc, lam):
    """The constrained joint accelerations at the last ``tree_pass`` and nonlinear effects
    in ``w.h`` (``nle_joint``), under generalized forces tau (nj,) (N m, N; gravity
    excluded):

        M a - G^T lambda = tau - h,   G a = -gamma - Kd G v - Kp e,

    by :func:`crba`, :func:`ltl` and the Schur complement of the closure rows. Writes
    acc (nj,) (rad/s^2, m/s^2) and lam (3 nc,) (the KKT unknown -lambda, N, as
    ``tree_kernel.reduced_accelerations`` returns it), ``w.Mz`` (L) and ``w.kkt``
    (scratch). Returns 0, or k > 0 if M (k <= nj) or the Schur matrix is singular."""
    nj = tr.ints[0]
    nc3 = 3 * tr.ints[2]
    kp = tr.floats[0]
    kd = tr.floats[1]
    L = w.Mz
    crba(tr, w, runs, nruns, L)
    info = ltl(tr, runs, nruns, L)
    if info != 0:
        return info
    K = w.kkt
    # rows 0..nc3-1: L^-T G^T (one closure row each), row nc3: L^-T (tau - h)
    for c in range(nc3):
        for i in range(nj):
            K[c, i] = w.G[c, i]
        _solve_lt(tr, runs, nruns, L, K[c, :nj])
    for i in range(nj):
        K[nc3, i] = tau[i] - w.h[i]
    _solve_lt(tr, runs, nruns, L, K[nc3, :nj])
    # Schur system in rows nc3 + 1 .. 2 nc3, columns 0 .. nc3
    r0 = nc3 + 1
    for a in range(nc3):
        for b in range(a, nc3):
            s = 0.0
            for i in range(nj):
                s += K[a, i] * K[b, i]
            K[r0 + a, b] = s
            K[r0 + b, a] = s
        s = -w.gamma[a] - kd * w.Gv[a] - kp * w.res[a]
        for i in range(nj):
            s -= K[a, i] * K[nc3, i]
        K[r0 + a, nc3] = s
    Sm = K[r0:r0 + nc3, :nc3 + 1]
    if _gauss_solve(Sm, nc3) != 0:
        return nj + 1
    for i in range(nj):
        s = K[nc3, i]
        for a in range(nc3):
            s += K[a, i] * Sm[a, nc3]
        acc[i] = s
    _solve_l(tr, runs, nruns, L, acc)
    for a in range(nc3):
        lam[a] = -Sm[a, nc3]
    return 0


# ------------------------------------------- compact (path-ordered) factorisation
def ancestor_lists(parent, anc, depth):
    """Each joint's ancestors root first: anc[i, m] (m < depth[i]) with anc[i, depth[i] - 1]
    the parent. On a tree the ancestors of anc[i, m] are anc[i, :m], so joint i's row of
    M (or L) over its ancestors, stored in this order, has the ancestors' rows as its
    prefixes (:func:`ltl_compact`). parent (nj,) int; anc (nj, >= max depth) int."""
    for i in range(parent.size):
        d = 0
        j = parent[i]
        while j >= 0:
            d += 1
            j = parent[j]
        depth[i] = d
        j = parent[i]
        m = d - 1
        while j >= 0:
            anc[i, m] = j
            m -= 1
            j = parent[j]


def crba_compact(tr, w, anc, depth, cm, ch, ci, ld, lc):
    """M at the last tree pass in the compact layout: ld[i] = M[i, i], lc[i, m] =
    M[i, anc[i, m]] (:func:`ancestor_lists`); the same sums as :func:`crba`. cm, ch,
    ci: :func:`_composite_inertias` scratch."""
    nj = tr.ints[0]
    _composite_inertias(tr, w, cm, ch, ci)
    S = w.S
    for i in range(nj):
        l0, l1, l2, n0, n1, n2 = _composite_force(S, i, cm, ch, ci)
        ld[i] = S[i, 0] * l0 + S[i, 1] * l1 + S[i, 2] * l2 + S[i, 3] * n0 + S[i, 4] * n1 \
            + S[i, 5] * n2
        for m in range(depth[i]):
            j = anc[i, m]
            lc[i, m] = S[j, 0] * l0 + S[j, 1] * l1 + S[j, 2] * l2 + S[j, 3] * n0 \
                + S[j, 4] * n1 + S[j, 5] * n2


def ltl_compact(tr, anc, depth, ld, lc):
    """M = L^T L in place on :func:`crba_compact`'s layout (ld the diagonal of L, lc[i, m]
    = L[i, anc[i, m]]): :func:`ltl`'s elimination, each joint k's update of its ancestors
    a dense rank-1 update of the prefixes lc[a_m, :m] -= L[k, a_m] lc[k, :m] (no index
    lists in the inner loop). Returns 0, or k + 1 if the pivot of joint k is not
    positive."""
    nj = tr.ints[0]
    for k in range(nj - 1, -1, -1):
        d = ld[k]
        if not d > 0.0:
            return k + 1
        d = math.sqrt(d)
        ld[k] = d
        inv = 1.0 / d
        dk = depth[k]
        for m in range(dk):
            lc[k, m] *= inv
        for m in range(dk):
            i = anc[k, m]
            x = lc[k, m]
            ld[i] -= x * x
            for jj in range(m):
                lc[i, jj] -= x * lc[k, jj]
    return 0


def full_accelerations_compact(tr, w, anc, depth, usup, ld, lc, yb, sm, cm, ch, ci, tau,
                               acc, lam):
    """:func:`full_accelerations` on the compact factor: the same equations

        M a - G^T lambda = tau - h,   G a = -gamma - Kd G v - Kp e,

    by :func:`crba_compact`, :func:`ltl_compact` and the Schur complement of the closure
    rows, the 3 nc + 1 right-hand sides Y = L^-T [G^T | tau - h] solved together in
    yb (nj, 3 nc + 1) (closure k's columns only where usup[i, k], the joints on its two
    frames' paths: zero elsewhere), the Schur system in sm (3 nc, 3 nc + 1). Writes acc (nj,)
    (rad/s^2, m/s^2) and lam (3 nc,) (-lambda, N); returns 0, or k > 0 if M (k <= nj)
    or the Schur matrix is singular."""
    nj = tr.ints[0]
    nc3 = 3 * tr.ints[2]
    kp = tr.floats[0]
    kd = tr.floats[1]
    crba_compact(tr, w, anc, depth, cm, ch, ci, ld, lc)
    info = ltl_compact(tr, anc, depth, ld, lc)
    if info != 0:
        return info
    nc = tr.ints[2]
    for i in range(nj):
        for c in range(nc3):
            yb[i, c] = w.G[c, i]
        yb[i, nc3] = tau[i] - w.h[i]
    # Y = L^-T [G^T | f], rows from the leaves up; closure kk's three columns only on
    # the rows of its frames' paths (usup[i, kk]; zero elsewhere, and they stay zero)
    for i in range(nj - 1, -1, -1):
        inv = 1.0 / ld[i]
        x = yb[i, nc3] * inv
        yb[i, nc3] = x
        for m in range(depth[i]):
            yb[anc[i, m], nc3] -= lc[i, m] * x
        for kk in range(nc):
            if usup[i, kk]:
                c0 = 3 * kk
                x0 = yb[i, c0] * inv
                x1 = yb[i, c0 + 1] * inv
                x2 = yb[i, c0 + 2] * inv
                yb[i, c0], yb[i, c0 + 1], yb[i, c0 + 2] = x0, x1, x2
                for m in range(depth[i]):
                    j = anc[i, m]
                    lm = lc[i, m]
                    yb[j, c0] -= lm * x0
                    yb[j, c0 + 1] -= lm * x1
                    yb[j, c0 + 2] -= lm * x2
    # Schur system (Y_G^T Y_G) lambda = b - Y_G^T y_f (sums over the rows where both
    # columns can be nonzero)
    for a in range(nc3):
        for b in range(nc3 + 1):
            sm[a, b] = 0.0
    for i in range(nj):
        for ka in range(nc):
            if usup[i, ka]:
                for a in range(3 * ka, 3 * ka + 3):
                    ya = yb[i, a]
                    sm[a, nc3] += ya * yb[i, nc3]
                    for b in range(a, nc3):
                        if usup[i, b // 3]:
                            sm[a, b] += ya * yb[i, b]
    for a in range(nc3):
        for b in range(a):
            sm[a, b] = sm[b, a]
        sm[a, nc3] = -w.gamma[a] - kd * w.Gv[a] - kp * w.res[a] - sm[a, nc3]
    if _gauss_solve(sm, nc3) != 0:
        return nj + 1
    # a = L^-1 (y_f + Y_G lambda), rows from the root down
    for i in range(nj):
        s = yb[i, nc3]
        for kk in range(nc):
            if usup[i, kk]:
                for a in range(3 * kk, 3 * kk + 3):
                    s += yb[i, a] * sm[a, nc3]
        for m in range(depth[i]):
            s -= lc[i, m] * acc[anc[i, m]]
        acc[i] = s / ld[i]
    for a in range(nc3):
        lam[a] = -sm[a, nc3]
    return 0


def tree_pass_full(tr, q, v, w, anc, depth):
    """:func:`~crank_slider.tree_kernel.tree_pass` for the identity basis without its
    per-body Jacobians: ``tr`` from :func:`_trees_light` (no active columns, so the
    pass writes kinematics, velocities, bias accelerations, world inertias, frames,
    closure residual, G v and drift, station angles and rates, and zero G and jz),
    then G (3 nc, nj) and the stations' rows jz (5, nj) from the motion subspaces of
    the joints on each frame's path (J T's column c of body j is S_c there). Same
    results as tree_pass on the identity tree (tests/test_full_kernel.py)."""
    tree_pass(tr, q, v, w)
    S = w.S
    nc = tr.ints[2]
    f_st = tr.ints[5]
    G = w.G
    for k in range(nc):
        fr = w.fR[2 * k]  # the first frame's rotation: G's rows are in its axes
        r00, r10, r20 = fr[0, 0], fr[1, 0], fr[2, 0]
        r01, r11, r21 = fr[0, 1], fr[1, 1], fr[2, 1]
        r02, r12, r22 = fr[0, 2], fr[1, 2], fr[2, 2]
        for side in range(2):  # the second point adds, then the first subtracts
            f = 2 * k + 1 - side
            j = tr.fr_joint[f]
            x0, x1, x2 = w.fp[f, 0], w.fp[f, 1], w.fp[f, 2]
            sg = 1.0 if side == 0 else -1.0
            for mm in range(depth[j] + 1):
                c = j if mm == depth[j] else anc[j, mm]
                g0 = S[c, 0] + S[c, 4] * x2 - S[c, 5] * x1
                g1 = S[c, 1] + S[c, 5] * x0 - S[c, 3] * x2
                g2 = S[c, 2] + S[c, 3] * x1 - S[c, 4] * x0
                G[3 * k, c] += sg * (r00 * g0 + r10 * g1 + r20 * g2)
                G[3 * k + 1, c] += sg * (r01 * g0 + r11 * g1 + r21 * g2)
                G[3 * k + 2, c] += sg * (r02 * g0 + r12 * g1 + r22 * g2)
    for k in range(5):
        j = tr.fr_joint[f_st + k]
        for mm in range(depth[j] + 1):
            c = j if mm == depth[j] else anc[j, mm]
            w.jz[k, c] = S[c, 5]


def _extras(fb, ib, hdr):
    """The buffers full_rhs and full_jac read besides the trees (_EXTRA_LAYOUT), as views:
    (k_idx, k, c_mat, crank_idx, crank_w, fo, tau, acc, lam, a_inv, v_zero, anc, depth,
    usup, ld, lc, yb, sm, cm, ch, ci)."""
    return (_a1(ib, hdr, _X0), _a1(fb, hdr, _X0 + 1), _a2(fb, hdr, _X0 + 2),
            _a1(ib, hdr, _X0 + 3), _a1(fb, hdr, _X0 + 4), _a1(fb, hdr, _X0 + 5),
            _a1(fb, hdr, _X0 + 6), _a1(fb, hdr, _X0 + 7), _a1(fb, hdr, _X0 + 8),
            _a2(fb, hdr, _X0 + 9), _a1(fb, hdr, _X0 + 10), _a2(ib, hdr, _X0 + 13),
            _a1(ib, hdr, _X0 + 14), _a2(ib, hdr, _X0 + 15), _a1(fb, hdr, _X0 + 17),
            _a2(fb, hdr, _X0 + 18), _a2(fb, hdr, _X0 + 19), _a2(fb, hdr, _X0 + 20),
            _a1(fb, hdr, _X0 + 21), _a2(fb, hdr, _X0 + 22), _a3(fb, hdr, _X0 + 23))


def _kkt_identity(tr, w, tau_z, zdd, lam):
    """Stands for ``reduced_accelerations`` in the signals' compiled copy (the identity
    basis: tau_z = tau, w.h = nle): :func:`full_accelerations` with the ancestor runs
    made here."""
    nj = tr.ints[0]
    runs = np.empty((nj, nj, 2), dtype=np.int64)
    nruns = np.empty(nj, dtype=np.int64)
    ancestor_runs(tr, runs, nruns)
    return full_accelerations(tr, w, runs, nruns, tau_z, zdd, lam)


def _station_acc_jz(tr, w, zdd, out):
    """Stands for ``station_accelerations`` in the compact signals' copy of
    ``signal_row``: the stations' angular accelerations about K (rad/s^2, out (5,))
    for joint accelerations zdd (nj,), bias plus jz zdd (:func:`tree_pass_full`
    leaves the stations' rows in ``w.jz``, no per-body Jacobians)."""
    f_st = tr.ints[5]
    nj = tr.ints[0]
    for k in range(5):
        j = tr.fr_joint[f_st + k]
        s = w.A[j, 5]
        for c in range(nj):
            s += w.jz[k, c] * zdd[c]
        out[k] = s
    return out


def full_signals(fb, ib, hdr, consts, gas_tab, ts, Q, V, out):
    """The signals of ``reduced_kernel.SIGNAL_NAMES`` at joint states (Q[i], V[i]) (rad,
    m; rad/s, m/s; Q, V (m, nj)) and times ts[i] (s, (m,)) into out[i] (m, len(SIGNAL_NAMES)),
    on the right-hand side's own path: per sample :func:`tree_pass_full`,
    ``plant_forces``, ``nle_joint`` and :func:`full_accelerations_compact` (the
    accelerations :func:`full_rhs` gives at that state), then ``signal_row`` (the
    one-row signal algebra both plants share). Returns 0, or the first sample with a
    singular mass, Schur or dependent block + 1."""
    tr, w = _trees_light(fb, ib, hdr)
    (k_idx, kv, c_mat, c_idx, c_w, fo, tau, acc, lam, _, _, anc, depth, usup, ld, lc, yb,
     sm, cm, ch, ci) = _extras(fb, ib, hdr)
    nc3 = 3 * tr.ints[2]
    sacc = np.zeros(5)
    s_dep = np.zeros(nc3)
    sys = np.zeros((nc3, nc3 + 1))
    s_st = np.zeros(5)
    pw = np.zeros(N_WORKS)
    for n in range(ts.size):
        q = Q[n]
        v = V[n]
        tree_pass_full(tr, q, v, w, anc, depth)
        plant_forces(consts, gas_tab, ts[n], q, v, w.jz, w.ang, c_idx, c_w, k_idx, kv, c_mat,
                     tr.ints[4], fo, tau, pw)
        nle_joint(tr, w, w.h)
        if full_accelerations_compact(tr, w, anc, depth, usup, ld, lc, yb, sm, cm, ch, ci,
                                      tau, acc, lam) != 0:
            return n + 1
        if signal_row(tr, w, fo, acc, q, v, sacc, sys, s_dep, s_st, out[n]) != 0:
            return n + 1
    return 0


def full_project(fb, ib, hdr, q, v, tol, max_iter, info):
    """(q, v) (nj,) moved onto the closures in place:
    :func:`~crank_slider.tree_kernel.project_state` on the full trees (the identity
    basis: Newton steps on the dependent joints to ``tol`` (m) in at most
    ``max_iter``, then the dependent velocities with G v = 0), as
    ``CrankSlider.project_position`` and ``project_velocity``. info (2,): Newton steps
    and the residual (m) before the velocity step. Returns 0, or 1 for a singular
    dependent block."""
    tr, w = _trees(fb, ib, hdr)
    return project_state(tr, w, q, v, tol, max_iter, info)


def closure_at(fb, ib, hdr, q):
    """The light tree pass at joint positions q (nj,) and zero rates: the closure residual
    (m) in ``w.res`` (and ``w.q`` = q)."""
    tr, w = _trees_light(fb, ib, hdr)
    (_, _, _, _, _, _, _, _, _, _, vz, anc, depth, _, _, _, _, _, _, _,
     _) = _extras(fb, ib, hdr)
    tree_pass_full(tr, q, vz, w, anc, depth)


def _no_mass(tr, w):
    """Stands for ``mass_reduced`` in the signals' compiled copy: full_accelerations
    builds M itself."""
    return w.Mz


def full_rhs(fb, ib, hdr, consts, gas_tab, t, y, dy):
    """dy = f(t, y) of the full plant, y = (q (nj), v (nj), works (9)) (rad, m; rad/s,
    m/s; J): v, the constrained accelerations, the power of each force (W, the order
    of ``dynamics.WORK_NAMES``). Returns 0, or the singular pivot (> 0).

    :func:`tree_pass_full`, ``plant_forces``, ``nle_joint`` and
    :func:`full_accelerations_compact`; the same quantities as :func:`full_rhs_dense`
    (the kernel before, kept for the benchmark and checked beside this one) to
    round-off."""
    tr, w = _trees_light(fb, ib, hdr)
    (k_idx, kv, c_mat, c_idx, c_w, fo, tau, acc, lam, _, _, anc, depth, usup, ld, lc, yb,
     sm, cm, ch, ci) = _extras(fb, ib, hdr)
    nj = tr.ints[0]
    q = y[:nj]
    v = y[nj:2 * nj]
    tree_pass_full(tr, q, v, w, anc, depth)
    plant_forces(consts, gas_tab, t, q, v, w.jz, w.ang, c_idx, c_w, k_idx, kv, c_mat,
                 tr.ints[4], fo, tau, dy[2 * nj:2 * nj + N_WORKS])
    nle_joint(tr, w, w.h)
    info = full_accelerations_compact(tr, w, anc, depth, usup, ld, lc, yb, sm, cm, ch, ci,
                                      tau, acc, lam)
    for i in range(nj):
        dy[i] = v[i]
        dy[nj + i] = acc[i]
    return info


def full_rhs_dense(fb, ib, hdr, consts, gas_tab, t, y, dy):
    """:func:`full_rhs` as it was before the compact factor (``tree_pass`` with the
    per-body Jacobians, :func:`full_accelerations` on the dense (nj, nj) factor): the
    baseline of ``benchmarks/bench_full_rhs.py``, checked against Pinocchio in
    tests/test_full_kernel.py as full_rhs is. Same arguments and results."""
    tr, w = _trees(fb, ib, hdr)
    (k_idx, kv, c_mat, c_idx, c_w, fo, tau, acc, lam, _, _, _, _, _, _, _, _, _, _, _,
     _) = _extras(fb, ib, hdr)
    runs = _a3(ib, hdr, _X0 + 11)
    nruns = _a1(ib, hdr, _X0 + 12)
    nj = tr.ints[0]
    q = y[:nj]
    v = y[nj:2 * nj]
    tree_pass(tr, q, v, w)
    plant_forces(consts, gas_tab, t, q, v, w.jz, w.ang, c_idx, c_w, k_idx, kv, c_mat,
                 tr.ints[4], fo, tau, dy[2 * nj:2 * nj + N_WORKS])
    nle_joint(tr, w, w.h)
    info = full_accelerations(tr, w, runs, nruns, tau, acc, lam)
    for i in range(nj):
        dy[i] = v[i]
        dy[nj + i] = acc[i]
    return info


def _constrained_inverse(fb, ib, hdr, q):
    """A = M^-1 - M^-1 G^T (G M^-1 G^T)^-1 G M^-1 (nj, nj) at joint positions q (zero
    velocity) into the ``a_inv`` buffer (1/(kg m^2), 1/kg): M^-1 = L^-1 L^-T from the
    compact LTL factor (L also left dense in ``w.Mz``, zero off the tree sparsity; L^-1
    by rows over each joint's ancestors), the 3 nc x 3 nc Schur matrix by Cholesky;
    plain loops, no BLAS or LAPACK call (numba's np.linalg and @ go through OpenBLAS,
    whose threads ran beside the Radau loop). Returns 0 or the singular pivot."""
    tr, w = _trees_light(fb, ib, hdr)
    (_, _, _, _, _, _, _, _, _, A, vz, anc, depth, _, ld, lc, _, _, cm, ch,
     ci) = _extras(fb, ib, hdr)
    nj = tr.ints[0]
    nc3 = 3 * tr.ints[2]
    tree_pass_full(tr, q, vz, w, anc, depth)
    crba_compact(tr, w, anc, depth, cm, ch, ci, ld, lc)
    info = ltl_compact(tr, anc, depth, ld, lc)
    if info != 0:
        return info
    L = w.Mz
    for i in range(nj):
        for j in range(nj):
            L[i, j] = 0.0
        L[i, i] = ld[i]
        for m in range(depth[i]):
            L[i, anc[i, m]] = lc[i, m]
    # X = L^-1 (lower triangular) row by row, each row an axpy over the rows of its
    # ancestors (L's tree sparsity; X[k, j] = 0 for j > k), then M^-1 = X X^T (rows'
    # dot products): contiguous inner loops
    X = np.zeros((nj, nj))
    for i in range(nj):
        xi = X[i]
        for m in range(depth[i]):
            k = anc[i, m]
            lik = lc[i, m]
            xk = X[k]
            for j in range(k + 1):
                xi[j] -= lik * xk[j]
        inv = 1.0 / ld[i]
        for j in range(i):
            xi[j] *= inv
        xi[i] = inv
    for i in range(nj):
        xi = X[i]
        for j in range(i + 1):
            xj = X[j]
            s = 0.0
            for k in range(j + 1):
                s += xi[k] * xj[k]
            A[i, j] = s
            A[j, i] = s
    # wg = G M^-1 (nc3, nj), S = wg G^T = R^T R (Cholesky), X = S^-1 wg
    wg = np.zeros((nc3, nj))
    for a in range(nc3):
        ga = w.G[a]
        for i in range(nj):
            g = ga[i]
            if g != 0.0:
                row = A[i]
                for j in range(nj):
                    wg[a, j] += g * row[j]
    R = np.zeros((nc3, nc3))
    for a in range(nc3):
        for b in range(a, nc3):
            s = 0.0
            for i in range(nj):
                s += wg[a, i] * w.G[b, i]
            R[a, b] = s
    for a in range(nc3):
        d = R[a, a]
        for k in range(a):
            d -= R[k, a] * R[k, a]
        if not d > 0.0:
            return nj + 1
        d = math.sqrt(d)
        R[a, a] = d
        for b in range(a + 1, nc3):
            s = R[a, b]
            for k in range(a):
                s -= R[k, a] * R[k, b]
            R[a, b] = s / d
    Y = wg.copy()
    for j in range(nj):
        for a in range(nc3):  # R^-T
            s = Y[a, j]
            for k in range(a):
                s -= R[k, a] * Y[k, j]
            Y[a, j] = s / R[a, a]
        for a in range(nc3 - 1, -1, -1):  # R^-1
            s = Y[a, j]
            for k in range(a + 1, nc3):
                s -= R[a, k] * Y[k, j]
            Y[a, j] = s / R[a, a]
    for a in range(nc3):  # A -= wg^T Y, row axpys
        ya = Y[a]
        for i in range(nj):
            g = wg[a, i]
            ai = A[i]
            for j in range(nj):
                ai[j] -= g * ya[j]
    return 0


def full_jac(fb, ib, hdr, y, J):
    """The modal Jacobian of :func:`full_rhs` at y into J (n, n), n = 2 nj + 9:
    dq'/dv = I, da/dq = -A K on the compliant joints, da/dv = -A C, zero elsewhere (A
    the constrained inverse mass, also left in the ``a_inv`` buffer). Returns 0 or the
    singular pivot."""
    (k_idx, kv, c_mat, _, _, _, _, _, _, A, _, _, _, _, _, _, _, _, _, _,
     _) = _extras(fb, ib, hdr)
    nj = A.shape[0]
    n = J.shape[0]
    info = _constrained_inverse(fb, ib, hdr, y[:nj])
    for r in range(n):
        for c in range(n):
            J[r, c] = 0.0
    if info != 0:
        return info
    for i in range(nj):
        J[i, nj + i] = 1.0
    for r in range(nj):
        row = J[nj + r]
        for m in range(k_idx.size):
            row[k_idx[m]] = -A[r, k_idx[m]] * kv[m]
        # -(A C)[r, :] (plain loops: no BLAS thread; the inner loop vectorises)
        for m in range(nj):
            a = A[r, m]
            if a != 0.0:
                cm_row = c_mat[m]
                for c in range(nj):
                    row[nj + c] -= a * cm_row[c]
    return 0


def full_mass(fb, ib, hdr, q, M):
    """M(q) (nj, nj) by :func:`crba`, both triangles (for checks)."""
    tr, w = _trees(fb, ib, hdr)
    vz = _a1(fb, hdr, _X0 + 10)
    runs = _a3(ib, hdr, _X0 + 11)
    nruns = _a1(ib, hdr, _X0 + 12)
    nj = tr.ints[0]
    tree_pass(tr, q, vz, w)
    for i in range(nj):
        for j in range(nj):
            M[i, j] = 0.0
    crba(tr, w, runs, nruns, M)
    for i in range(nj):
        j = tr.parent[i]
        while j >= 0:
            M[j, i] = M[i, j]
            j = tr.parent[j]


def full_inverse_mass(fb, ib, hdr, q, A):
    """The constrained inverse mass A(q) (nj, nj) (for checks and the modes); returns 0
    or the singular pivot."""
    info = _constrained_inverse(fb, ib, hdr, q)
    A[:, :] = _a2(fb, hdr, _X0 + 9)
    return info


_FUNCTIONS = (_a1, _a2, _a3, _trees, _trees_light, _trees_with, ancestor_runs,
              _composite_inertias, _composite_force, crba, ltl, _solve_lt, _solve_l,
              full_accelerations, ancestor_lists, crba_compact, ltl_compact,
              full_accelerations_compact, tree_pass_full, _extras, _kkt_identity, _no_mass,
              full_rhs, full_rhs_dense, _constrained_inverse, full_jac, full_mass,
              full_inverse_mass, _station_acc_jz, full_signals, full_project, closure_at)
_INLINE = ("_a1", "_a2", "_a3", "_trees", "_trees_light", "_trees_with", "_extras",
           "_composite_force")
#: full_rhs and the kernels it calls (none allocates): compiled without reference counts
_LEAN = ("full_rhs", "tree_pass_full", "full_accelerations_compact", "crba_compact",
         "ltl_compact", "_composite_inertias")
_COMPILED: dict | None = None


def kernels() -> dict | None:
    """This module's kernels compiled by numba (with the compiled force kernels), by
    name, plus ``signals_at``: :func:`crank_slider.reduced_kernel.signals_at` with
    :func:`full_accelerations` for the reduced KKT solve (the dense signals path), and
    ``signal_row``: :func:`crank_slider.reduced_kernel.signal_row` with
    :func:`_station_acc_jz` (what :func:`full_signals` calls); None when numba is
    missing."""
    global _COMPILED
    if _COMPILED is None:
        fks = fk.kernels()
        if fks is None:
            return None
        from . import _jit
        from . import reduced_kernel as rkm
        from . import tree_kernel as tk
        from ._numba_cache import import_numba

        numba = import_numba()
        # fast-math without the no-NaN / no-Inf assumptions (a non-finite state stays
        # detectable), no division-by-zero checks: tree_kernel's options
        opts = {"fastmath": {"nsz", "arcp", "contract", "reassoc"}, "error_model": "numpy"}
        # the right-hand side and what it calls allocate nothing: compiled without numba's
        # reference counting (_jit.without_refcounts), with copies of the tree kernels it
        # calls compiled so too (the shared ones count every array of their tuple
        # arguments on entry): full_rhs 25.5 -> 22.0 us (in one process, results to 2e-13)
        lean = dict(opts, **_jit.without_refcounts())
        tree = {f.__name__: _jit.compile_copy(f.py_func, {}, "_lean", numba, lean)
                for f in (tk.tree_pass, tk.nle_joint)}
        sa = _jit.compile_functions([_station_acc_jz], options=opts)
        if sa is None:  # pragma: no cover - numba imported by force_kernels
            return None
        row = _jit.compile_copy(rkm.signal_row,
                                {"station_accelerations": sa["_station_acc_jz"]}, "_jz", numba)
        out = _jit.compile_functions(_FUNCTIONS, overrides={"plant_forces": fks["plant_forces"],
                                                            "signal_row": row, **tree},
                                     inline=_INLINE, options=opts,
                                     function_options={n: lean for n in _LEAN})
        if out is None:  # pragma: no cover - numba imported by force_kernels
            return None
        out["signal_row"] = row
        rks = rkm.kernels()
        out["signals_at"] = _jit.compile_copy(
            rkm.signals_at, {"mass_reduced": out["_no_mass"],
                             "signal_row": rks["signal_row"],  # one row's algebra, compiled
                             "reduced_accelerations": out["_kkt_identity"],
                             "applied_scalars": fks["applied_scalars"],
                             "force_powers": fks["force_powers"]}, "_full", numba)
        _COMPILED = out
    return _COMPILED


def _layout_check(nt, layout, what: str) -> None:
    names = tuple(name for name, _, _ in layout)
    if tuple(nt._fields) != names:
        raise FullKernelUnavailable(f"{what} fields {nt._fields} differ from the layout "
                                    "full_kernel unpacks (update _TREE_LAYOUT / _WORK_LAYOUT "
                                    "and _trees)")
    for (name, kind, ndim), a in zip(layout, nt, strict=True):
        if a.dtype.kind != kind or a.ndim != ndim:
            raise FullKernelUnavailable(f"{what}.{name} is {a.dtype}, {a.ndim}-d; full_kernel "
                                        f"unpacks kind {kind!r}, {ndim}-d")


def _singular(info: int, nj: int) -> str:
    """The message of a kernel's nonzero return: a zero pivot of the mass matrix's LTL
    factorisation (1..nj) or the closures' Schur complement not positive definite
    (nj + 1: dependent closure rows)."""
    if info == nj + 1:
        return "closure matrix singular: its Schur complement G M^-1 G^T is not positive definite"
    return f"singular mass matrix (zero pivot at joint {info} of {nj})"


class FullKernel:
    """One full lumped elastic plant packed for the compiled kernels (made once per plant:
    :func:`full_kernel`).

    Parameters
    ----------
    plant : CrankSlider
        The full lumped elastic plant (``elastic=True``, ``reduction=None``).

    Attributes
    ----------
    nj : int
        Joints (= nq = nv).
    ny : int
        State size 2 nj + 9.
    tree : TreeArrays
        The exported model (views of the buffers).
    work : TreeWork
        The scratch the last kernel call wrote (views of the buffers: ``work.res`` the
        closure residual in m of the last state; ``work.Mz`` the factor L, dense, after
        :meth:`constrained_inverse_mass` / :meth:`jac`: the right-hand side keeps its
        compact factor in the ``ld`` / ``lc`` buffers).
    anc, depth : ndarray of int64, shapes (nj, max depth), (nj,)
        Each joint's ancestors root first (:func:`ancestor_lists`): the compact
        factor's layout.

    Notes
    -----
    The buffers hold the scratch of the kernel calls: one evaluation at a time per
    object. :func:`full_kernel` keeps one per plant as a template; callers that may run
    concurrently (each PlantODE, each signals call) work on a :meth:`copy`.
    """

    def __init__(self, plant: CrankSlider) -> None:
        if not plant.elastic or plant.basis is not None:
            raise FullKernelUnavailable("not the full lumped elastic plant")
        k = kernels()
        if k is None:
            raise FullKernelUnavailable("numba is not available")
        self._k = k
        tr = export_tree(plant, np.eye(plant.nv))
        w = new_work(tr)
        _layout_check(tr, _TREE_LAYOUT, "TreeArrays")
        _layout_check(w, _WORK_LAYOUT, "TreeWork")
        nj = int(tr.ints[0])
        nc3 = 3 * int(tr.ints[2])
        k_idx, kv, c_mat, c_idx, c_w = plant.force_arrays()
        runs = np.zeros((nj, nj, 2), dtype=np.int64)
        nruns = np.zeros(nj, dtype=np.int64)
        k["ancestor_runs"](tr, runs, nruns)
        runs = np.ascontiguousarray(runs[:, :max(1, int(nruns.max()))])
        # the compact factor's layout: ancestors root first, and the joints on the closure
        # frames' paths (where the closure rows of G and of L^-T G^T can be nonzero)
        anc = np.zeros((nj, max(1, nj)), dtype=np.int64)
        depth = np.zeros(nj, dtype=np.int64)
        k["ancestor_lists"](np.ascontiguousarray(tr.parent), anc, depth)
        dmax = max(1, int(depth.max()))
        anc = np.ascontiguousarray(anc[:, :dmax])
        usup = np.zeros((nj, max(1, nc3 // 3)), dtype=np.int64)
        for kk in range(nc3 // 3):
            for f in tr.fr_joint[2 * kk:2 * kk + 2]:
                usup[f, kk] = 1
                usup[anc[f, :depth[f]], kk] = 1
        extras = (k_idx, kv, c_mat, c_idx, c_w, np.zeros(fk.N_OUT), np.zeros(nj), np.zeros(nj),
                  np.zeros(nc3), np.zeros((nj, nj)), np.zeros(nj), runs, nruns,
                  anc, depth, usup, np.zeros(nj, dtype=np.int64), np.zeros(nj),
                  np.zeros((nj, dmax)), np.zeros((nj, nc3 + 1)), np.zeros((nc3, nc3 + 1)),
                  np.zeros(nj), np.zeros((nj, 3)), np.zeros((nj, 3, 3)))
        arrays = list(tr) + list(w) + list(extras)
        kinds = [k for _, k, _ in _TREE_LAYOUT + _WORK_LAYOUT + _EXTRA_LAYOUT]
        hdr = np.zeros((len(arrays), 4), dtype=np.int64)
        sizes = {"f": 0, "i": 0}
        for r, (a, kind) in enumerate(zip(arrays, kinds, strict=True)):
            hdr[r, 0] = sizes[kind]
            hdr[r, 1:1 + a.ndim] = a.shape
            sizes[kind] += a.size
        fb = np.zeros(max(sizes["f"], 1))
        ib = np.zeros(max(sizes["i"], 1), dtype=np.int64)
        self.fb, self.ib, self.hdr = fb, ib, hdr
        for view, a in zip(self._set_views(), arrays, strict=True):
            view[...] = a
        self.nj = nj
        self.ny = 2 * nj + N_WORKS
        self.i_piston = int(tr.ints[4])
        self._rhs = k["full_rhs"]
        self._jac = k["full_jac"]
        # no kernel call yet: no q for which work.res would be the closure residual
        # (project trusts work.res only at the q of the last call)
        self.work.q[:] = np.nan

    def _set_views(self) -> list[np.ndarray]:
        """tree, work and the inverse-mass scratch as views of this kernel's buffers; returns
        every array's view (the layouts' order)."""
        views = []
        for r, (_, kind, ndim) in enumerate(_TREE_LAYOUT + _WORK_LAYOUT + _EXTRA_LAYOUT):
            buf = self.fb if kind == "f" else self.ib
            shape = tuple(int(x) for x in self.hdr[r, 1:1 + ndim])
            o = int(self.hdr[r, 0])
            views.append(buf[o:o + int(np.prod(shape, dtype=np.int64))].reshape(shape))
        self.tree = TreeArrays(*views[:_N_TREE])
        self.work = TreeWork(*views[_N_TREE:_X0])
        self._a_inv = views[_X0 + 9]
        self.anc = views[_X0 + 13]
        self.depth = views[_X0 + 14]
        return views

    def copy(self) -> FullKernel:
        """The same kernel with scratch of its own (the buffers copied, ~0.1 ms): the
        kernels release the GIL and write their scratch into the buffers, so each
        caller that may run beside another (a PlantODE, a signals call; threads, a
        threaded Dask worker) takes its own copy."""
        new = object.__new__(FullKernel)
        new.__dict__.update(self.__dict__)
        new.fb, new.ib = self.fb.copy(), self.ib.copy()
        new._set_views()
        return new

    # ------------------------------------------------------------- calls
    def rhs_into(self, cf: CompiledForcing, t: float, y: np.ndarray, dy: np.ndarray) -> int:
        """dy = f(t, y) (both (ny,), contiguous float64) under the packed forcing ``cf``;
        returns 0 or the singular pivot."""
        return self._rhs(self.fb, self.ib, self.hdr, cf.consts, cf.gas_tab, t, y, dy)

    def rhs(self, cf: CompiledForcing, t: float, y: np.ndarray) -> np.ndarray:
        """dy/dt (ny,) at (t, y) under the packed forcing ``cf``."""
        dy = np.empty(self.ny)
        info = self._rhs(self.fb, self.ib, self.hdr, cf.consts, cf.gas_tab, float(t),
                         np.ascontiguousarray(y, dtype=float), dy)
        if info != 0:
            raise np.linalg.LinAlgError(_singular(info, self.nj))
        return dy

    def jac(self, y: np.ndarray) -> np.ndarray:
        """The modal Jacobian (ny, ny) at y (:func:`full_jac`)."""
        j = np.empty((self.ny, self.ny))
        info = self._jac(self.fb, self.ib, self.hdr, np.ascontiguousarray(y, dtype=float), j)
        if info != 0:
            raise np.linalg.LinAlgError(_singular(info, self.nj))
        return j

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """M(q) (nj, nj) by the compiled CRBA (kg m^2, kg m, kg)."""
        m = np.empty((self.nj, self.nj))
        self._k["full_mass"](self.fb, self.ib, self.hdr, np.ascontiguousarray(q, dtype=float), m)
        return m

    def constrained_inverse_mass(self, q: np.ndarray) -> np.ndarray:
        """A(q) (nj, nj) from the LTL factorisation and the closures' Schur complement."""
        a = np.empty((self.nj, self.nj))
        info = self._k["full_inverse_mass"](self.fb, self.ib, self.hdr,
                                            np.ascontiguousarray(q, dtype=float), a)
        if info != 0:
            raise np.linalg.LinAlgError(_singular(info, self.nj))
        return a

    def project(self, y: np.ndarray, tol: float) -> np.ndarray | None:
        """The state y = (q, v, works) (ny,) moved onto the closures (positions by
        Newton on the dependent joints to 1e-14 m in at most 50 steps, velocities with
        G v = 0, works unchanged: ``CrankSlider.project_position`` and
        ``project_velocity``, compiled: :func:`full_project`) if its largest closure
        error exceeds ``tol`` (m), else None (as ``PlantODE.project_if_off``). Raises
        ``AssemblyError`` as project_position does (residual above 1e-11 m after 50
        steps)."""
        from .plant import AssemblyError

        nj = self.nj
        out = np.array(y, dtype=float)
        q, v = out[:nj], out[nj:2 * nj]
        if not np.array_equal(self.work.q, q):  # else the last kernel call's residual
            self.closure_residual(q)
        err = self.closure_error()
        if err <= tol:
            return None
        info = np.zeros(2)
        if self._k["full_project"](self.fb, self.ib, self.hdr, q, v, 1e-14, 50, info) != 0:
            raise np.linalg.LinAlgError(f"singular closure Jacobian on the dependent joints "
                                        f"(closure error {err:.3g} m before the projection)")
        if not info[1] < 1e-11:
            raise AssemblyError(f"closure residual {info[1]:.3g} m after 50 Newton steps "
                                f"(must fall below 1e-11 m; {err:.3g} m before)")
        return out

    def closure_residual(self, q: np.ndarray) -> float:
        """Largest closure residual (m) at joint positions q (nj,) (one light tree pass:
        :func:`closure_at`; the residual is left in ``work.res``)."""
        self._k["closure_at"](self.fb, self.ib, self.hdr, np.ascontiguousarray(q, dtype=float))
        return self.closure_error()

    def closure_error(self) -> float:
        """Largest closure residual (m) at the state of the last kernel call."""
        return float(np.max(np.abs(self.work.res)))

    def signals(self, cf: CompiledForcing, t: np.ndarray, q: np.ndarray, v: np.ndarray, *,
                dense: bool = False) -> dict[str, np.ndarray]:
        """Every signal of ``reduced_kernel.SIGNAL_NAMES`` at the states (q[i], v[i]) and
        times t[i] (one compiled call for all samples; ``solver_iterations`` is 0: a direct
        solve).

        Parameters
        ----------
        cf : CompiledForcing
        t : ndarray, shape (m,)
            Times, s.
        q, v : ndarray, shape (m, nj)
            Joint positions (rad, m) and velocities (rad/s, m/s).
        dense : bool
            False (default): :func:`full_signals`, the right-hand side's compact path.
            True: the previous path (``signals_at`` with the dense factor and the
            per-body Jacobians), kept as the benchmark's baseline; the same values to
            rounding (tests/test_full_kernel.py).
        """
        from .reduced_kernel import SIGNAL_NAMES

        t = np.ascontiguousarray(t, dtype=float)
        q = np.ascontiguousarray(np.atleast_2d(q), dtype=float)
        v = np.ascontiguousarray(np.atleast_2d(v), dtype=float)
        out = np.zeros((t.size, len(SIGNAL_NAMES)))
        if not dense:
            bad = self._k["full_signals"](self.fb, self.ib, self.hdr, cf.consts, cf.gas_tab,
                                          t, q, v, out)
            if bad != 0:
                raise np.linalg.LinAlgError("singular mass or closure matrix at sample "
                                            f"{bad - 1}")
            return {k: out[:, j].copy() for j, k in enumerate(SIGNAL_NAMES)}
        nj = self.nj
        nc3 = 3 * int(self.tree.ints[2])
        bad = self._k["signals_at"](self.tree, self.work, np.zeros(nj), cf.consts, cf.gas_tab,
                                    np.zeros(fk.N_OUT), np.zeros(nj), np.zeros(nj),
                                    np.zeros(nc3), t, q, v, out)
        if bad != 0:
            raise np.linalg.LinAlgError(f"singular mass or closure matrix at sample {bad - 1}")
        return {k: out[:, j].copy() for j, k in enumerate(SIGNAL_NAMES)}


def full_kernel(plant: CrankSlider) -> FullKernel:
    """The plant's :class:`FullKernel` (made once per plant; raises
    :class:`FullKernelUnavailable` with the reason when it cannot be made)."""
    cache = plant.__dict__.get("_full_kernel")
    if cache is None:
        try:
            cache = (FullKernel(plant), None)
        except FullKernelUnavailable as exc:
            cache = (None, exc.reason)
        plant.__dict__["_full_kernel"] = cache
    if cache[0] is None:
        raise FullKernelUnavailable(cache[1])
    return cache[0]
