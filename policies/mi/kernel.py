"""Fused numba kernel of the mutual-information Monte Carlo (eq. 1, 10): value and position gradient in one pass.

Computes, per selected robot particle ``b``, what :func:`policies.mi.mixture.row_terms`
computes with numpy (the readable reference, compared in ``tests/test_mi_kernel.py``):
``I_b = H(W_b) - T_b`` with ``T_b = sum_p pw_p (log p_b(z_p) - log(w_j N_j(z_p)))`` at
the sample points ``z_p = mu_j + sqrt(v_j) eps_p`` of eq. (10), and ``dI_b / dx_b`` through
the range model of eq. (1). The differences to the reference are round-off (below 1e-12
relative, tested):

* the log-sum-exp runs over the row's own merged components, not its padding (the
  reference's padding terms are exp(-700) ~ 1e-304 of the largest);
* ``exp`` is :func:`_exp_inplace`, a Cody-Waite reduction and a degree-13 Taylor
  polynomial (within 1 ulp on [-700, 600]), written so that LLVM vectorises it (numba's
  own ``exp`` is a scalar libm call);
* sums run in another order (vectorised).

Four points at a time, the loops run over the row's U components (contiguous, k-major
``(K, U)`` arrays): the exponents ``L_pj - shift_p``, their ``exp``, the sums giving
``p(z_p)`` and ``d log p / dz``, then, with the responsibilities ``gamma_pj = e_pj /
sum_j e_pj`` known, the responsibility-weighted moments of the gradient are added in
place. Nothing of size (points x components) is stored: memory is O(K U) per row,
whatever ``chunk_elements`` is. The sample design (:class:`policies.mi.selection.Design`)
comes in as built; only the robot positions change between calls.

Compiled with ``cache=True``: the first process on a machine compiles (about 10 s on
this 2-core machine, ``slass_lab/benchmarks/bench_decision.py``); later ones load the cache.
"""

from __future__ import annotations

import math
from typing import Any

import numba as nb
import numpy as np

from slass_env.belief.vmath import exp_taylor
from slass_env.model.range_model import RangeModel

from .selection import Design

__all__ = ["row_terms_numba"]

_LOG_2PI = math.log(2.0 * math.pi)
_LOG2E = 1.4426950408889634
_LN2_HI = 6.93147180369123816490e-01  # ln 2 in two parts (Cody-Waite): n * _LN2_HI is exact
_LN2_LO = 1.90821492927058770002e-10
_SHIFTER = 6755399441055744.0 + 1023.0  # 1.5 * 2^52 + the exponent bias: n + _SHIFTER holds n + 1023 in its low bits

# No reassociation where the order of operations matters (the exp's range reduction);
# reassociation only in the reductions, so that LLVM vectorises them.
_EXACT: dict[str, Any] = dict(
    cache=True, fastmath={"nsz", "arcp", "contract"}, nogil=True, error_model="numpy", boundscheck=False
)
_REASSOC: dict[str, Any] = dict(_EXACT, fastmath={"nsz", "arcp", "contract", "reassoc"})
_F_BLOCKS = 13  # (K, U) blocks of the workspace of _row


@nb.njit(**_EXACT)
def _exp_inplace(ex, bits, u):  # pragma: no cover - compiled
    """ex[:u] <- exp(max(ex, -700)) (ex <= 600): x = n ln2 + r, |r| <= ln2 / 2, exp(r) by Horner, times 2^n.

    2^n is built without a float -> int64 conversion (which AVX2 lacks, so LLVM would
    scalarise it): ``n + _SHIFTER`` (exact) has ``n + 1023`` in its low mantissa bits, and
    shifting its bit pattern left by 52 leaves exactly the exponent field of 2^n.
    """
    fb = bits.view(np.float64)
    for j in range(u):
        x = max(ex[j], -700.0)
        n = np.floor(x * _LOG2E + 0.5)
        r = (x - n * _LN2_HI) - n * _LN2_LO
        ex[j] = exp_taylor(r)
        fb[j] = n + _SHIFTER
    for j in range(u):
        bits[j] = bits[j] << 52  # 2^n, built in the exponent bits
    for j in range(u):
        ex[j] *= fb[j]


@nb.njit(**_REASSOC)
def _sum4(e0, e1, e2, e3, u, out):  # pragma: no cover - compiled
    """out[i] = sum_j e_i[j] for four rows."""
    s0 = s1 = s2 = s3 = 0.0
    for j in range(u):
        s0 += e0[j]
        s1 += e1[j]
        s2 += e2[j]
        s3 += e3[j]
    out[0], out[1], out[2], out[3] = s0, s1, s2, s3


@nb.njit(**_REASSOC)
def _dot4(e0, e1, e2, e3, m, iv, z, u, out):  # pragma: no cover - compiled
    """out[i] = sum_j e_i[j] (m[j] - z[i] iv[j]) for four rows."""
    z0, z1, z2, z3 = z[0], z[1], z[2], z[3]
    s0 = s1 = s2 = s3 = 0.0
    for j in range(u):
        s0 += e0[j] * (m[j] - z0 * iv[j])
        s1 += e1[j] * (m[j] - z1 * iv[j])
        s2 += e2[j] * (m[j] - z2 * iv[j])
        s3 += e3[j] * (m[j] - z3 * iv[j])
    out[0], out[1], out[2], out[3] = s0, s1, s2, s3


@nb.njit(**_EXACT)
def _components(x, comp, cw, u, alpha0, alpha, s2, floor, f, lj, lc):  # pragma: no cover - compiled
    """Eq. (1) per robot and component into the k-major workspace ``f``; returns (H(W), max_j lc_j).

    f[0] dx, f[1] dy, f[2] r (robot - component offsets and distances), f[3] var,
    f[4] 1/var, f[5] mu - centre, f[6] (mu - centre)/var, f[7] -1/(2 var), f[12] sqrt(var), each (K, U);
    lj[j] = lc_j - (mu_j - centre)^T V_j^-1 (mu_j - centre) / 2 with lc_j = log w_j -
    log((2 pi)^(K/2) prod_k sqrt(var_jk)), so that L_pj = log(w_j N_j(z_p)) = lj_j +
    sum_k (z_pk muv_jk - z_pk^2 / (2 var_jk)) for the centred points z_p.
    """
    k = x.shape[0]
    h_w = 0.0
    for j in range(u):
        lw = math.log(cw[j])
        h_w -= cw[j] * lw
        lj[j] = lw - 0.5 * k * _LOG_2PI
    for kk in range(k):
        centre = 0.0  # a constant shift of the means against round-off (the result does not depend on it)
        for j in range(u):
            ddx = x[kk, 0] - comp[j, 0]
            ddy = x[kk, 1] - comp[j, 1]
            rr = math.sqrt(ddx * ddx + ddy * ddy)
            vv = max(rr * s2, floor)
            f[0, kk, j] = ddx
            f[1, kk, j] = ddy
            f[2, kk, j] = rr
            f[3, kk, j] = vv
            f[12, kk, j] = math.sqrt(vv)
            f[4, kk, j] = 1.0 / vv
            f[7, kk, j] = -0.5 / vv
            f[5, kk, j] = alpha0 + alpha * rr
            centre += cw[j] * f[5, kk, j]
        for j in range(u):
            f[5, kk, j] -= centre
            f[6, kk, j] = f[5, kk, j] * f[4, kk, j]
            lj[j] -= 0.5 * math.log(f[3, kk, j])
    lc_max = -np.inf
    for j in range(u):
        lc[j] = lj[j]
        lc_max = max(lc_max, lj[j])
    for kk in range(k):
        for j in range(u):
            lj[j] -= 0.5 * f[5, kk, j] * f[6, kk, j]
    return h_w, lc_max


@nb.njit(**_EXACT)
def _row(
    x, comp, cw, u, npts, pidx, pw, eps, alpha0, alpha, s2, floor, want_grad, f, v, ebuf, bits, zc, lane, grad_out
):  # pragma: no cover - compiled
    """I_b = H(W) - T of one robot particle (returned), and dI_b/dx_b into ``grad_out`` (K, 2) if ``want_grad``.

    Workspace: ``f`` (13, K, U) (see :func:`_components`; f[8:12] accumulate dT/dmu,
    dT/dvar and the moments gz, gzz), ``v`` (3, U) (lj, g1, lc), ``ebuf`` and ``bits`` (4 U),
    ``zc`` (K, 4), ``lane`` (5, 4). Points are taken four at a time, so that every pass over
    the components serves four points; a last incomplete group is padded with weight 0.
    """
    k = x.shape[0]
    h_w, lc_max = _components(x, comp, cw, u, alpha0, alpha, s2, floor, f, v[0], v[2])
    inv_v, muc, muv, nhalf_iv, sd = f[4], f[5], f[6], f[7], f[12]
    dt_mu, dt_var, gz, gzz = f[8], f[9], f[10], f[11]
    # g1, gz, gzz: sum_p pw_p gamma_pj (1, z_p, z_p^2), the moments of dT/d(mu, var) at fixed z
    lj, g1, lc = v[0], v[1], v[2]
    for j in range(u):
        g1[j] = 0.0
    for kk in range(k):
        for j in range(u):
            dt_mu[kk, j] = 0.0
            dt_var[kk, j] = 0.0
            gz[kk, j] = 0.0
            gzz[kk, j] = 0.0
    shift, l_own, sc, tot, wts = lane[0], lane[1], lane[2], lane[3], lane[4]
    e0, e1, e2, e3 = ebuf[0:u], ebuf[u : 2 * u], ebuf[2 * u : 3 * u], ebuf[3 * u : 4 * u]
    t = 0.0
    for q0 in range(0, npts, 4):
        for i in range(4):
            p = q0 + i if q0 + i < npts else 0
            wts[i] = pw[p] if q0 + i < npts else 0.0
            jo = pidx[p]
            acc = 0.0
            for kk in range(k):
                zc[kk, i] = muc[kk, jo] + sd[kk, jo] * eps[p, kk]
                acc += eps[p, kk] * eps[p, kk]
            l_own[i] = lc[jo] - 0.5 * acc  # log(w_j N_j(z)) at z = mu_j + sd_j eps
            # L_pj - shift <= 600 for every j; the own term >= -166 (see policies.mi.mixture.point_terms)
            shift[i] = max(l_own[i], lc_max - 600.0)
        c0, c1, c2, c3 = -shift[0], -shift[1], -shift[2], -shift[3]
        for j in range(u):
            e0[j] = lj[j] + c0
            e1[j] = lj[j] + c1
            e2[j] = lj[j] + c2
            e3[j] = lj[j] + c3
        for kk in range(k):
            a0, a1, a2, a3 = zc[kk, 0], zc[kk, 1], zc[kk, 2], zc[kk, 3]
            b0, b1, b2, b3 = a0 * a0, a1 * a1, a2 * a2, a3 * a3
            mv = muv[kk]
            hv = nhalf_iv[kk]
            for j in range(u):
                e0[j] += a0 * mv[j] + b0 * hv[j]
                e1[j] += a1 * mv[j] + b1 * hv[j]
                e2[j] += a2 * mv[j] + b2 * hv[j]
                e3[j] += a3 * mv[j] + b3 * hv[j]
        _exp_inplace(ebuf, bits, 4 * u)
        _sum4(e0, e1, e2, e3, u, tot)
        for i in range(4):
            t += wts[i] * (shift[i] + math.log(tot[i]) - l_own[i])
            sc[i] = wts[i] / tot[i]
        if not want_grad:
            continue
        s0, s1, s2_, s3 = sc[0], sc[1], sc[2], sc[3]
        for j in range(u):
            g1[j] += s0 * e0[j] + s1 * e1[j] + s2_ * e2[j] + s3 * e3[j]
        for kk in range(k):
            a0, a1, a2, a3 = s0 * zc[kk, 0], s1 * zc[kk, 1], s2_ * zc[kk, 2], s3 * zc[kk, 3]
            b0, b1, b2, b3 = a0 * zc[kk, 0], a1 * zc[kk, 1], a2 * zc[kk, 2], a3 * zc[kk, 3]
            gzk = gz[kk]
            gzzk = gzz[kk]
            for j in range(u):
                gzk[j] += a0 * e0[j] + a1 * e1[j] + a2 * e2[j] + a3 * e3[j]
                gzzk[j] += b0 * e0[j] + b1 * e1[j] + b2 * e2[j] + b3 * e3[j]
            # d log p / dz_k = sum_j gamma_j (mu_jk - z_k) / v_jk, through z = mu_own + sqrt(v_own) eps
            _dot4(e0, e1, e2, e3, muv[kk], inv_v[kk], zc[kk], u, tot)
            for i in range(min(4, npts - q0)):
                p = q0 + i
                jo = pidx[p]
                g = tot[i] * sc[i]
                dt_mu[kk, jo] += g
                dt_var[kk, jo] += g * eps[p, kk] / (2.0 * sd[kk, jo]) + 0.5 * wts[i] * inv_v[kk, jo]  # and -log N_own
    if want_grad:
        _position_gradient(f, g1, u, alpha, s2, floor, grad_out)
    return h_w - t


@nb.njit(**_EXACT)
def _position_gradient(f, g1, u, alpha, s2, floor, grad_out):  # pragma: no cover - compiled
    """dI/dx (K, 2): dT/d(mu, var) at fixed z from the moments, plus the point terms; mu = alpha0 + alpha r,
    var = max(r sigma_z2, floor), I = H(W) - T."""
    dx, dy, r, inv_v, muc = f[0], f[1], f[2], f[4], f[5]
    dt_mu, dt_var, gz, gzz = f[8], f[9], f[10], f[11]
    for kk in range(dx.shape[0]):
        gx = 0.0
        gy = 0.0
        for j in range(u):
            mc = muc[kk, j]
            iv = inv_v[kk, j]
            d_mu = dt_mu[kk, j] + (gz[kk, j] - mc * g1[j]) * iv
            d_var = dt_var[kk, j] + 0.5 * ((gzz[kk, j] - 2.0 * mc * gz[kk, j] + mc * mc * g1[j]) * iv - g1[j]) * iv
            rr = r[kk, j]
            if rr > 0.0:
                dv = 0.0 if rr * s2 <= floor else s2
                dr = -(alpha * d_mu + dv * d_var) / rr  # dI/dr / r
                gx += dr * dx[kk, j]
                gy += dr * dy[kk, j]
        grad_out[kk, 0] = gx
        grad_out[kk, 1] = gy


@nb.njit(**_EXACT)
def _rows(x, comp, cw, counts, npts, pidx, pw, eps, alpha0, alpha, s2, floor, want_grad):  # pragma: no cover
    b, k = x.shape[0], x.shape[1]
    u_max = comp.shape[1]
    f = np.empty((_F_BLOCKS, k, u_max))
    v = np.empty((3, u_max))
    ebuf = np.empty(4 * u_max)
    bits = np.empty(4 * u_max, dtype=np.int64)
    zc = np.empty((k, 4))
    lane = np.empty((5, 4))
    values = np.empty(b)
    grad = np.zeros(x.shape)
    for i in range(b):
        values[i] = _row(
            x[i], comp[i], cw[i], counts[i], npts[i], pidx[i], pw[i], eps[i], alpha0, alpha, s2, floor, want_grad,
            f, v, ebuf[: 4 * counts[i]], bits, zc, lane, grad[i],
        )  # fmt: skip
    return values, grad


def row_terms_numba(
    x: np.ndarray, design: Design, model: RangeModel, want_grad: bool, chunk_elements: int = 0
) -> tuple[np.ndarray, np.ndarray | None]:
    """Per design row: ``I_b`` (B,) and ``dI_b / dx_b`` (B, K, 2) (None without ``want_grad``), by the fused kernel.

    The same quantities as :func:`policies.mi.mixture.row_terms` (see the module
    docstring); ``chunk_elements`` is accepted for the same signature and not needed
    (memory is O(K U)).
    """
    values, grad = _rows(
        np.ascontiguousarray(x, dtype=np.float64),
        design.comp,
        design.cw,
        design.counts,
        design.npts,
        design.pidx,
        design.pw,
        design.eps,
        model.alpha0,
        model.alpha,
        model.sigma_z2,
        model.variance_floor,
        bool(want_grad),
    )
    return values, (grad if want_grad else None)
