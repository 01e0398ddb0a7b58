"""The Gaussian-mixture kernel of the mutual-information Monte Carlo (eq. 1, 10), with its derivatives.

:mod:`policies.mi.objective` writes eq. (10) per robot particle as
``I_i = H(W_i) - T_i`` with ``T_i = sum_j w_ij E_{z ~ N_ij}[-log gamma_ij(z)]`` and
estimates ``T_i`` at sample points ``z_p = mu_j + sqrt(v_j) eps_p``. This module evaluates,
for a chunk of robot particles, the per-component quantities of the range model (eq. 1,
:class:`Components`), the weighted sum of ``-log gamma_own(z_p) = log p_i(z_p) -
log(w_j N_j(z_p))`` over a block of points by one batched log-sum-exp
(:func:`point_terms`), and the chain rule from the component means and variances to the
robot positions (:func:`position_gradient`). :func:`row_terms` puts them together per row
of a :class:`~policies.mi.selection.Design`, in chunks: the readable numpy reference of
the fused kernel :func:`policies.mi.kernel.row_terms_numba`, which computes the same.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from slass_env.model.range_model import LOG_2PI, RangeModel

from .selection import Design

__all__ = ["Components", "point_terms", "position_gradient", "row_terms"]


class Components:
    """Per-component quantities of a chunk of robot particles (eq. 1), shapes (B, U, ...)."""

    def __init__(self, x: np.ndarray, comp: np.ndarray, cw: np.ndarray, model: RangeModel):
        k = x.shape[1]
        self.diff = x[:, None, :, :] - comp[:, :, None, :]  # (B, U, K, 2)
        self.r = np.sqrt(self.diff[..., 0] ** 2 + self.diff[..., 1] ** 2)  # (B, U, K)
        mu, self.var = model.mean_variance(self.r)
        self.valid = cw > 0
        self.logw = np.log(np.where(self.valid, cw, 1.0))  # 0 on padding
        self.h_w = -np.sum(cw * self.logw, axis=1)  # H(W_i), (B,)
        self.inv_v = 1.0 / self.var
        centre = np.sum(cw[..., None] * mu, axis=1)  # (B, K), a constant shift against round-off
        self.muc = mu - centre[:, None, :]
        self.muv = self.muc * self.inv_v
        # L_pj = log(w_j N_j(z_p)) = lc_j - (z_p - mu_j)^T V_j^-1 (z_p - mu_j) / 2 <= lc_j
        self.lc = self.logw - 0.5 * (np.sum(np.log(self.var), axis=2) + k * LOG_2PI)
        self.lj = self.lc - 0.5 * np.sum(self.muc * self.muv, axis=2)
        self.lj[~self.valid] -= 5000.0  # padding (a copy of component 0, log w = 0): exp(L - shift) -> 0
        self.lc_max = np.max(np.where(self.valid, self.lc, -np.inf), axis=1)  # (B,)
        self.feat_c = np.concatenate(
            [-0.5 * self.inv_v, self.muv, self.lj[..., None], np.ones(cw.shape + (1,))], axis=2
        )
        self.grad_c = np.concatenate([self.inv_v, self.muv], axis=2)  # (B, U, 2K)


def point_terms(
    c: Components, pidx: np.ndarray, pw: np.ndarray, eps: np.ndarray, want_grad: bool
) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
    """T = sum_p pw_p (-log gamma_own(z_p)) over a block of points, (B,), and dT/dmu, dT/dvar (B, U, K).

    The only (B, P, U) array is built by one batched matrix product and used in place.
    """
    b, p = pidx.shape
    u, k = c.muc.shape[1:]
    rows = np.arange(b)[:, None]
    # sample points z = mu_j + sqrt(v_j) eps of component j = pidx
    var_p = c.var[rows, pidx]
    sd_p = np.sqrt(var_p)
    zc = c.muc[rows, pidx] + sd_p * eps  # (B, P, K), centred
    l_own = c.logw[rows, pidx] - 0.5 * (np.sum(np.log(var_p) + eps * eps, axis=2) + k * LOG_2PI)
    # per-point shift for the log-sum-exp without a max pass: L_pj - shift <= 600 since
    # L_pj <= max_j lc_j, and the own term L_own - shift >= -(766 - 600) for any float64
    # weight (>= 5e-324), variance ratio and eps in the tables
    shift = np.maximum(l_own, c.lc_max[:, None] - 600.0)  # (B, P)
    ones_p = np.ones((b, p, 1))
    feat_z = np.concatenate([zc * zc, zc, ones_p, -shift[..., None]], axis=2)  # (B, P, 2K+2)
    e = np.matmul(feat_z, c.feat_c.transpose(0, 2, 1))  # (B, P, U): L_pj - shift_p
    # exp(-700) ~ 1e-304 is negligible against the own term; the clip keeps numpy's exp
    # off its very slow underflow path (10x slower on broad beliefs)
    np.maximum(e, -700.0, out=e)
    np.exp(e, out=e)
    tot = np.sum(e, axis=2)  # (B, P)
    logp = shift + np.log(tot)  # log p_i(z_p)
    t = np.sum(pw * (logp - l_own), axis=1)  # the own log-density is in closed form
    if not want_grad:
        return t, None, None
    # responsibilities gamma_pj = e_pj / tot_p are never formed: the normalisation and the
    # point weights go to the small factors of the two products below
    inv_tot = 1.0 / tot
    # g_pk = d log p / d z_pk = sum_j gamma_pj (mu_jk - z_pk) / v_jk
    a = np.matmul(e, c.grad_c) * inv_tot[..., None]  # (B, P, 2K)
    g = a[..., k:] - zc * a[..., :k]  # (B, P, K)
    sc = (pw * inv_tot)[..., None]
    mom = np.matmul(e.transpose(0, 2, 1), np.concatenate([ones_p, zc, zc * zc], axis=2) * sc)  # (B, U, 1+2K)
    g1, gz, gzz = mom[..., :1], mom[..., 1 : 1 + k], mom[..., 1 + k :]
    # dT/dmu, dT/dvar through the mixture density at fixed z ...
    dt_mu = (gz - c.muc * g1) * c.inv_v
    dt_var = 0.5 * ((gzz - 2.0 * c.muc * gz + c.muc * c.muc * g1) * c.inv_v - g1) * c.inv_v
    # ... through the points z = mu_j + sqrt(v_j) eps, and the own log-density -log N_j(z(eps))
    gw = g * pw[..., None]
    p_var = gw * eps / (2.0 * sd_p) + 0.5 * pw[..., None] / var_p
    flat = (rows * u + pidx).ravel()
    for kk in range(k):
        dt_mu[..., kk] += np.bincount(flat, weights=gw[..., kk].ravel(), minlength=b * u).reshape(b, u)
        dt_var[..., kk] += np.bincount(flat, weights=p_var[..., kk].ravel(), minlength=b * u).reshape(b, u)
    return t, dt_mu, dt_var


def position_gradient(c: Components, dt_mu: np.ndarray, dt_var: np.ndarray, model: RangeModel) -> np.ndarray:
    """dI/dx (B, K, 2) from dT/dmu, dT/dvar: I = H(W) - T, mu = alpha0 + alpha r, var = max(r sigma_z2, floor)."""
    floored = c.r * model.sigma_z2 <= model.variance_floor
    dr = -(model.alpha * dt_mu + np.where(floored, 0.0, model.sigma_z2) * dt_var)  # dI/dr, (B, U, K)
    dr = np.where(c.valid[..., None] & (c.r > 0), dr / np.where(c.r > 0, c.r, 1.0), 0.0)
    return np.einsum("buk,bukd->bkd", dr, c.diff)


def row_terms(
    x: np.ndarray, design: Design, model: RangeModel, want_grad: bool, chunk_elements: int
) -> tuple[np.ndarray, np.ndarray | None]:
    """Per design row ``b``: ``I_b = H(W_b) - T_b`` (B,) and ``dI_b / dx_b`` (B, K, 2), by numpy.

    ``x (B, K, 2)`` are the positions of the design's robot particles. Rows, and points
    within a row if need be, are taken in chunks so that the (points x components)
    array never exceeds ``chunk_elements`` entries.
    """
    comp, cw, counts, pidx, pw, eps = design.comp, design.cw, design.counts, design.pidx, design.pw, design.eps
    rows = max(1, chunk_elements // max(1, pidx.shape[1] * comp.shape[1]))
    values = np.empty(x.shape[0])
    grad = np.zeros_like(x) if want_grad else None
    for start in range(0, x.shape[0], rows):
        sl = slice(start, start + rows)
        nb = int(counts[sl].max())
        c = Components(x[sl], comp[sl, :nb], cw[sl, :nb], model)
        block = max(1, chunk_elements // (pidx.shape[1] * nb))
        t = np.zeros(c.h_w.shape)
        dt_mu: Any = 0.0  # the sums of the blocks' gradient terms (arrays) when want_grad
        dt_var: Any = 0.0
        for p0 in range(0, pidx.shape[1], block):
            pb = slice(p0, p0 + block)
            t_b, dm, dv = point_terms(c, pidx[sl, pb], pw[sl, pb], eps[sl, pb], want_grad)
            t += t_b
            if want_grad:
                dt_mu = dt_mu + dm
                dt_var = dt_var + dv
        values[sl] = c.h_w - t
        if grad is not None:  # want_grad
            grad[sl] = position_gradient(c, dt_mu, dt_var, model)
    return values, grad
