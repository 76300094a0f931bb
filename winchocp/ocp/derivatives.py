"""Jacobian and Hessian of the collocation NLP assembled from per-interval SX derivatives.

The collocation equations of an arc are one SX function of one interval mapped over the
arc's mesh (:func:`winchocp.ocp.parts.interval_function`).  CasADi's own derivatives of
that mapped MX graph propagate seeds through the whole map (several sweeps over every
interval per Jacobian) and its SX expansion inlines every interval (a build time growing
with the mesh).  Here instead the Jacobian and the Hessian of the Lagrangian of ONE interval
are SX functions of its inputs, mapped over the mesh like the equations; their nonzeros are
placed into the NLP's Jacobian and Hessian by constant sparse matrices computed once with
numpy.  This works because every input of an interval (its states, tensions, torques, start
time and step) is linear in the NLP unknowns.  The few remaining constraints (mesh
proportions, arc durations, continuity, junctions, bounds of the ``peak`` objective) and the
objective are differentiated by CasADi as usual.

Build time is then nearly independent of the mesh size and the evaluation runs through SX
code only (:func:`derivative_functions` returns the two functions for ``nlpsol``'s
``jac_g`` and ``hess_lag`` options).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np


@dataclass
class MappedCall:
    """One map of an interval function inside the NLP: ``base`` (SX, inputs ``ins`` linear
    in the unknowns, then a parameter input ``param``), ``n`` intervals, and which outputs
    went into which constraint block (``used``: block name -> output index)."""

    base: ca.Function
    n: int
    ins: list
    param: object
    used: dict = field(default_factory=dict)


def _linear_map(Z: ca.MX, w: ca.MX, p: ca.MX) -> np.ndarray:
    """(rows, cols, values) of the constant matrix dZ/dw of expressions Z linear in w."""
    J = ca.jacobian(Z, w)
    f = ca.Function("dZdw", [w, p], [J])
    A0 = f(np.zeros(w.numel()), np.zeros(p.numel()))
    A1 = f(np.random.default_rng(0).standard_normal(w.numel()), np.ones(p.numel()))
    if float(ca.norm_inf(A0 - A1)) > 1e-12 * max(1.0, float(ca.norm_inf(A0))):
        raise ValueError("an interval input is not linear in the NLP unknowns")
    r, c = A0.sparsity().get_triplet()
    return np.array(r, int), np.array(c, int), np.array(A0.nonzeros(), float)


def _ccs(nrow: int, ncol: int, rows: np.ndarray, cols: np.ndarray):
    """Sparsity of the unique (rows, cols) pairs and the nonzero index of every pair."""
    key = cols.astype(np.int64) * nrow + rows
    uniq, pos = np.unique(key, return_inverse=True)
    ur, uc = uniq % nrow, uniq // nrow
    colind = np.searchsorted(uc, np.arange(ncol + 1))
    return ca.Sparsity(nrow, ncol, colind.tolist(), ur.tolist()), pos


def _expand(q, a, A_rows):
    """For local nonzeros q acting on input rows a, the pairs (q, column, coefficient) of
    the unknowns each input row depends on (A_rows: per input row, arrays of columns and
    coefficients)."""
    start, cols, vals = A_rows
    counts = start[a + 1] - start[a]
    within = _within(counts)
    k = np.repeat(start[a], counts) + within
    return np.repeat(q, counts), cols[k], vals[k]


def _within(counts):
    """For groups of the given sizes laid end to end: each element's position in its group."""
    starts = np.cumsum(counts) - counts
    return np.arange(int(np.sum(counts))) - np.repeat(starts, counts)


def _pairs(qa, qb, nq):
    """Index pairs (i, j) with qa[i] == qb[j] (both sorted): every unknown of one factor of
    a Hessian nonzero with every unknown of the other."""
    cnt_b = np.bincount(qb, minlength=nq)
    start_b = np.concatenate([[0], np.cumsum(cnt_b)])
    cnt = cnt_b[qa]
    i = np.repeat(np.arange(qa.size), cnt)
    within = _within(cnt)
    return i, np.repeat(start_b[qa], cnt) + within


def _rows_of(r, c, v, nrows):
    order = np.argsort(r, kind="stable")
    start = np.searchsorted(r[order], np.arange(nrows + 1))
    return start, c[order], v[order]


def _local(call: MappedCall, names: list):
    """SX symbols of one interval, its used outputs stacked, and the unknown inputs stacked."""
    base = call.base
    sx_in = [ca.SX.sym(f"i{k}", base.sparsity_in(k)) for k in range(base.n_in())]
    outs = base(*sx_in)
    y = ca.vertcat(*[ca.vec(outs[call.used[nm]]) for nm in names])
    z = ca.vertcat(*[ca.vec(s) for s in sx_in[: len(call.ins)]])
    return sx_in, outs, y, z


def _global_index(sizes: list, offsets: list, n: int) -> np.ndarray:
    """Index in the stacked map arguments (or constraint rows) of local element e of
    interval k: offsets[i] + k * sizes[i] + e, for the concatenated locals."""
    idx = []
    for off, sz in zip(offsets, sizes):
        idx.append(off + np.arange(n)[:, None] * sz + np.arange(sz)[None, :])
    return np.hstack(idx)    # (n, total local size)


def derivative_functions(w: ca.MX, p: ca.MX, f: ca.MX, G, calls: list[MappedCall]):
    """``nlp_jac_g`` (x, p) -> (g, jac) and ``nlp_hess_l`` (x, p, lam_f, lam_g) -> triu
    Hessian for the NLP (w, p, f, G.stack()); ``calls`` made the constraint blocks named in
    their ``used``."""
    nw, ng = w.numel(), G.size
    lam_f, lam_g = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", ng)
    mapped = {nm for c in calls for nm in c.used}
    # the rest: every other constraint block, differentiated by CasADi
    parts = [ca.MX.zeros(G.blocks[nm][1], 1) if nm in mapped else part
             for nm, part in zip(G.blocks, G.parts)]
    g_rest = ca.vertcat(*parts)
    J = ca.jacobian(g_rest, w)
    H = ca.triu(ca.hessian(lam_f * f + ca.dot(lam_g, g_rest), w)[0])
    for call in calls:
        names = [nm for nm in G.blocks if nm in call.used]
        n = call.n
        sx_in, outs, y, z = _local(call, names)
        nin = len(call.ins)
        # stacked map arguments Z (the unknown inputs of all intervals) and dZ/dw
        Z = ca.vertcat(*[ca.vec(a) for a in call.ins])
        Ar, Ac, Av = _linear_map(Z, w, p)
        A_rows = _rows_of(Ar, Ac, Av, Z.numel())
        in_sizes = [sx_in[i].numel() for i in range(nin)]
        in_off = np.concatenate([[0], np.cumsum([call.ins[i].numel() for i in range(nin)])])[:-1]
        zidx = _global_index(in_sizes, in_off, n)                  # (n, nz_local)
        out_sizes = [outs[call.used[nm]].numel() for nm in names]
        out_off = [G.blocks[nm][0] for nm in names]
        gidx = _global_index(out_sizes, out_off, n)                # (n, ny_local)
        args = list(call.ins) + [call.param]
        # Jacobian: local nonzeros (r, a) -> global (row, unknown)
        Jl = ca.jacobian(y, z)
        lr, la = (np.array(t, int) for t in Jl.sparsity().get_triplet())
        nzl = lr.size
        jfun = ca.Function("jac_interval", sx_in, [ca.vertcat(*Jl.nonzeros())])
        nz = ca.vec(jfun.map(n)(*args))                                  # interval-major
        q = np.arange(n * nzl)
        rows = gidx[:, lr].ravel()
        a = zidx[:, la].ravel()
        qq, cc, coef = _expand(q, a, A_rows)
        sp, pos = _ccs(ng, nw, rows[qq], cc)
        P = ca.DM.triplet(pos.tolist(), qq.tolist(), coef.tolist(), sp.nnz(), n * nzl)
        J = J + ca.MX(sp, ca.mtimes(P, nz))
        # Hessian of lam^T y: local nonzeros (a, b) -> global (unknown, unknown), upper part
        lam_sx = [ca.SX.sym(f"l_{nm}", outs[call.used[nm]].sparsity()) for nm in names]
        Ly = sum(ca.dot(ls, outs[call.used[nm]]) for ls, nm in zip(lam_sx, names))
        Hl = ca.hessian(Ly, z)[0]
        ha, hb = (np.array(t, int) for t in Hl.sparsity().get_triplet())
        nhl = ha.size
        hfun = ca.Function("hess_interval", sx_in + lam_sx, [ca.vertcat(*Hl.nonzeros())])
        lam_args = [ca.reshape(lam_g[G.slice(nm)], outs[call.used[nm]].size1(),
                               G.blocks[nm][1] // outs[call.used[nm]].size1()) for nm in names]
        nzh = ca.vec(hfun.map(n)(*args, *lam_args))
        q = np.arange(n * nhl)
        qa, ca_, va = _expand(q, zidx[:, ha].ravel(), A_rows)
        qb, cb, vb = _expand(q, zidx[:, hb].ravel(), A_rows)
        ia, jb = _pairs(qa, qb, q.size)
        c1, c2 = ca_[ia], cb[jb]
        coef = va[ia] * vb[jb]
        qh = qa[ia]
        keep = c1 <= c2
        sp, pos = _ccs(nw, nw, c1[keep], c2[keep])
        P = ca.DM.triplet(pos.tolist(), qh[keep].tolist(), coef[keep].tolist(), sp.nnz(), n * nhl)
        H = H + ca.MX(sp, ca.mtimes(P, nzh))
    g = G.stack()
    jac_g = ca.Function("nlp_jac_g", [w, p], [g, J], ["x", "p"], ["g", "jac_g_x"])
    hess = ca.Function("nlp_hess_l", [w, p, lam_f, lam_g], [H],
                       ["x", "p", "lam_f", "lam_g"], ["hess_gamma_x_x"])
    return jac_g, hess
