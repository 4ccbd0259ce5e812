"""The refinement engine: nonlinear least squares over named parameter blocks.

Every refinement in sightline (Zhang/Bouguet intrinsics, Tsai's full optimisation, the stepwise
Scheimpflug steps, rig extrinsics, the projector, light planes) is a :class:`Problem` solved by this
engine. A problem is a set of named parameter **blocks** and a vectorised residual function:

* a *global* block is a vector (e.g. the camera's intrinsics) on which any residual may depend;
* a *per-item* block is an array ``(K, d)`` (e.g. one pose per view); residual row ``i`` depends on
  item ``row_items[block][i]`` only. This is the sparse, per-view block structure of the Jacobian.

The residual function receives ``{block: value}`` and returns ``(r, {block: J})`` with ``r`` of
shape (m,) and ``J`` of shape (m, n) for a global block, (m, d) for a per-item block (the row's
own item). Any subset of parameters can be frozen per solve, by block name (``"pose"``), by
``"block.column"`` (``"camera.k3"``) or by a column name that is unique among blocks (``"k3"``).

Solvers
-------
``"lm"`` (default): Levenberg–Marquardt on the normal equations. With one free per-item block the
per-item unknowns are eliminated by the Schur complement (one small dense system per item), so an
iteration costs O(views); otherwise a sparse direct solve. ``"scipy"``: ``scipy.optimize.least_squares``
(trf) with the same sparse Jacobian, kept to cross-check the engine (and used by the tests).

Robust losses (``"huber"``, ``"cauchy"``, ``"soft_l1"``) are iteratively reweighted per
observation (``row_dim`` rows form one observation, e.g. the u and v of a point).

Uncertainty: with ``σ̂² = Σ r² / (m − n_free)`` the covariance of the free parameters is
``σ̂² (JᵀJ)⁻¹`` at the solution; the result holds the covariance of the free global parameters
and the standard deviations of every parameter (0 for frozen ones). On the Schur path it also
keeps the exact factors of the joint covariance (``item_gain``, ``item_conditional``): with them
and the global covariance, the covariance of any function of globals and items follows without
forming the full matrix (:mod:`sightline.calibrate.uncertainty`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np
from threadpoolctl import ThreadpoolController

from sightline._docs import fill
from sightline.errors import ArgumentError, DegenerateGeometryError, SightlineError
from sightline.geometry.arrays import check_array, check_instance


@dataclass(frozen=True)
class Block:
    """A named parameter block.

    Parameters
    ----------
    value : (n,) for a global block, (K, d) for a per-item block.
    columns : names of the n (or d) columns.
    per_item : whether the block is per-item.
    name : str
        The block's name (``camera``, ``pose``, ...).
    """

    name: str
    value: np.ndarray
    columns: tuple[str, ...]
    per_item: bool = False

    def __post_init__(self):
        check_instance(self.name, "Block name", str)
        check_instance(self.columns, "Block columns", (tuple, list))
        check_array(self.value, f"block {self.name!r} value")
        v = np.array(self.value, dtype=float)
        if self.per_item:
            v = v.reshape(v.shape[0], -1) if v.size else v.reshape(0, len(self.columns))
        else:
            v = v.reshape(-1)
        if v.shape[-1] != len(self.columns):
            raise SightlineError(f"block {self.name!r}: {v.shape[-1]} values for {len(self.columns)} columns")
        object.__setattr__(self, "value", v)
        object.__setattr__(self, "columns", tuple(self.columns))


@dataclass(frozen=True)
class EngineResult:
    """The outcome of one solve.

    Parameters
    ----------
    values : dict
        Block name -> value (fixed parts included).
    std : dict
        Block name -> standard deviations (same shapes; 0 where fixed).
    covariance : ndarray
        Covariance of the free global parameters, named by ``covariance_names`` ("block.column").
    covariance_names : tuple of str
    residuals : ndarray
        (m,) at the solution (unweighted).
    rms : float
        sqrt(Σ r² / number of observations).
    group_rms : ndarray or None
        Per-group rms (e.g. per view), if groups were given.
    sigma : float
        σ̂, residual standard deviation per scalar residual.
    cost : float
        ½ Σ r².
    iterations : int
    converged : bool
    message : str
    free : tuple of str
        Names of the free parameters ("block.column" or "block[k].column").
    n_free : int
    item_covariance : dict
        Per-item block -> (K_free, d_free, d_free) covariances.
    columns : dict
        Block name -> column names.
    item_gain : dict
        Per-item block -> (K_free, d_free, n_global) gains ``X_k = V_k⁻¹ W_kᵀ`` (Schur path only; else empty):
        to first order item k moves as ``δL_k = −X_k δg + e_k``.
    item_conditional : dict
        Per-item block -> (K_free, d_free, d_free) covariance of ``e_k``, ``σ̂² V_k⁻¹`` (Schur path only).
    """

    values: dict                  #: block name -> value (fixed parts included)
    std: dict                     #: block name -> standard deviations (same shapes; 0 where fixed)
    covariance: np.ndarray        #: covariance of the free global parameters
    covariance_names: tuple       #: their names, "block.column"
    residuals: np.ndarray         #: (m,) at the solution (unweighted)
    rms: float                    #: sqrt(Σ r² / number of observations)
    group_rms: np.ndarray | None  #: per-group rms (e.g. per view), if groups were given
    sigma: float                  #: σ̂, residual standard deviation per scalar residual
    cost: float                   #: ½ Σ r²
    iterations: int
    converged: bool
    message: str
    free: tuple                   #: names of the free parameters ("block.column" or "block[k].column")
    n_free: int
    item_covariance: dict = field(default_factory=dict)  #: per-item block -> (K_free, d_free, d_free) covariances
    columns: dict = field(default_factory=dict)          #: block name -> column names
    #: per-item block -> (K_free, d_free, n_global) gains X_k = V_k⁻¹ W_kᵀ (Schur path only): to first
    #: order item k moves as δL_k = −X_k δg + e_k, the e_k independent of δg and of each other
    item_gain: dict = field(default_factory=dict)
    #: per-item block -> (K_free, d_free, d_free) covariance of e_k, σ̂² V_k⁻¹ (Schur path only)
    item_conditional: dict = field(default_factory=dict)

    @fill
    def value_of(self, block: str, column: str):
        """The value of one named column of a block (an array for a per-item block).

        %(engine_block_column)s
        """
        return self._column(self.values, block, column)

    @fill
    def std_of(self, block: str, column: str):
        """The standard deviation of one named column of a block.

        %(engine_block_column)s
        """
        return self._column(self.std, block, column)

    def _column(self, table: dict, block: str, column: str):
        # one column of a block of ``values`` or ``std`` (the last axis holds the columns)
        return table[block][..., self.columns[block].index(column)]


class ItemGram:
    """The Jacobian as per-item Gram matrices, what a problem's ``gram`` function returns beside ``r``.

    Parameters
    ----------
    gram : ndarray, shape (K, T, T)
        ``A_kᵀ A_k`` for each item k (in order), ``A_k`` the item's rows of ``[J r]``: the Jacobian
        columns of every block (at ``columns``) and the residuals in column ``T - 1``.
    columns : dict
        Block name -> ``slice`` of its columns in ``A``.
    """

    def __init__(self, gram, columns):
        self.gram = gram
        self.columns = columns


#: BLAS threads while the engine solves (None: leave the library's setting)
BLAS_THREADS = 1
_CONTROLLER = None


def blas_threads():
    """A context limiting BLAS to :data:`BLAS_THREADS` threads (the library scan is done once).

    Returns
    -------
    context manager
    """
    global _CONTROLLER
    if _CONTROLLER is None:
        _CONTROLLER = ThreadpoolController()
    if BLAS_THREADS is None:
        import contextlib

        return contextlib.nullcontext()
    return _CONTROLLER.limit(limits=BLAS_THREADS, user_api="blas")

_LOSSES = ("linear", "huber", "soft_l1", "cauchy")


def _irls_weights(s, loss, scale):
    """sqrt of ρ'(s/c²) per observation, s = squared residual norm."""
    z = s / scale**2
    if loss == "huber":
        w = np.where(z <= 1, 1.0, 1.0 / np.sqrt(np.maximum(z, 1e-300)))
    elif loss == "soft_l1":
        w = 1.0 / np.sqrt(1 + z)
    elif loss == "cauchy":
        w = 1.0 / (1 + z)
    else:
        w = np.ones_like(z)
    return np.sqrt(w)


class Problem:
    """A least-squares problem over named blocks (see the module docstring).

    Parameters
    ----------
    blocks : the parameter blocks with their initial values.
    residuals : callable ``f(values: dict) -> (r (m,), jacobians: dict)``.
    row_items : for each per-item block, (m,) item index of every residual row.
    row_dim : rows per observation (2 for image points); rms and robust weights are per observation.
    groups : optional (m // row_dim,) group id per observation for per-group rms (e.g. the view).
    gram : optional callable ``f(values: dict) -> (r (m,), G (K, T, T))``: the residuals and, instead of
        the Jacobian, each item's Gram matrix of its rows of ``[J r]`` (:class:`ItemGram`). The Schur
        path uses it when the loss is linear, every item is free, and the rows come grouped by item,
        each item with the same number: then no (m, n) Jacobian is formed (the function can make each
        item's products while its rows are in the cache). Otherwise ``residuals`` is used.
    gram_columns : dict
        With ``gram``: block name -> ``slice`` of that block's columns in ``[J r]``.
    """

    def __init__(self, blocks, residuals: Callable, row_items: dict | None = None, row_dim: int = 1,
                 groups=None, gram: Callable | None = None, gram_columns: dict | None = None):
        check_instance(blocks, "blocks", (list, tuple), "list of Block")
        for b in blocks:
            check_instance(b, "blocks[i]", Block)
        if not callable(residuals):
            raise ArgumentError(f"residuals must be a callable, got {type(residuals).__name__}")
        self.blocks = {b.name: b for b in blocks}
        if len(self.blocks) != len(blocks):
            raise SightlineError("block names must be unique")
        self.residuals = residuals
        self.row_items = {k: np.asarray(v, dtype=np.int64) for k, v in (row_items or {}).items()}
        for b in self.blocks.values():
            if b.per_item and b.name not in self.row_items:
                raise SightlineError(f"per-item block {b.name!r} needs row_items")
        self.row_dim = int(row_dim)
        self.groups = None if groups is None else np.asarray(groups, dtype=np.int64)
        if gram is not None and (not callable(gram) or not isinstance(gram_columns, dict)):
            raise ArgumentError("gram must be a callable and gram_columns a dict of block -> slice")
        self.gram = gram
        self.gram_columns = gram_columns or {}

    # ------------------------------------------------------------------ names
    def _resolve_fixed(self, fix, fixed_items):
        """Column masks of frozen parameters, per block; per-item blocks also get an item mask."""
        masks = {n: np.zeros(len(b.columns), bool) for n, b in self.blocks.items()}
        for name in fix:
            if name in self.blocks:
                masks[name][:] = True
                continue
            if "." in name:
                bn, col = name.split(".", 1)
                if bn in self.blocks and col in self.blocks[bn].columns:
                    masks[bn][self.blocks[bn].columns.index(col)] = True
                    continue
            owners = [bn for bn, b in self.blocks.items() if name in b.columns]
            if len(owners) == 1:
                masks[owners[0]][self.blocks[owners[0]].columns.index(name)] = True
            elif not owners:
                known = [f"{bn}.{c}" for bn, b in self.blocks.items() for c in b.columns]
                raise SightlineError(f"cannot fix {name!r}: no such parameter (known: {', '.join(known)})")
            else:
                raise SightlineError(f"cannot fix {name!r}: ambiguous between blocks {owners}; use block.column")
        items = {}
        for bn in fixed_items or {}:
            if bn not in self.blocks or not self.blocks[bn].per_item:
                raise SightlineError(f"fixed_items names {bn!r}, which is not a per-item block")
        for bn, b in self.blocks.items():
            if b.per_item:
                m = np.zeros(len(b.value), bool)
                if fixed_items and bn in fixed_items:
                    k = np.asarray(fixed_items[bn], dtype=int).reshape(-1)
                    if k.size and (k.min() < -len(m) or k.max() >= len(m)):
                        raise SightlineError(f"fixed_items[{bn!r}]: item index out of range 0..{len(m) - 1}")
                    m[k] = True
                items[bn] = m
        return masks, items

    # ------------------------------------------------------------------ solve
    def solve(self, fix=(), values: dict | None = None, fixed_items: dict | None = None, loss: str = "linear",
              loss_scale: float = 1.0, solver: str = "lm", max_iterations: int = 100, ftol: float = 1e-12,
              xtol: float = 1e-12, gtol: float = 1e-12, uncertainty: bool = True, damping: float = 1e-3,
              damping_shrink: float = 1.0 / 3.0, decrement_tol: float = 0.0) -> EngineResult:
        """Minimise ½ Σ r² over the free parameters; returns an :class:`EngineResult`.

        ``uncertainty=False`` skips the covariance (std 0, empty covariance), for intermediate steps.

        BLAS runs single-threaded during the solve (:data:`BLAS_THREADS`): the work is many small
        matrix products, where threads cost far more than they give — several times slower on a
        loaded two-core machine.

        Parameters
        ----------
        fix : sequence of str
            Parameters held at their value: ``block``, ``block.column`` or ``block[k].column``.
        values : dict, optional
            Starting values by block (default: the blocks' own).
        fixed_items : dict, optional
            Per-item block -> items held fixed.
        loss, loss_scale : str, float
            ``linear`` or a robust loss (``huber``, ``cauchy``, ``soft_l1``) and its scale.
        solver : str
            ``lm`` (the engine's sparse Levenberg–Marquardt) or ``scipy``.
        max_iterations : int
        ftol, xtol, gtol : float
            Convergence tolerances.
        uncertainty : bool
            Compute the covariance and standard deviations.
        damping : float, default 1e-3
            ``lm``: the initial λ, relative to the diagonal of the normal matrix (Marquardt's scaling).
        damping_shrink : float, default 1/3
            ``lm``: the smallest factor λ shrinks by after an accepted step (Nielsen's rule
            ``max(damping_shrink, 1 − (2ρ − 1)³)``, ρ the ratio of actual to predicted decrease).
        decrement_tol : float, default 0 (off)
            ``lm``: stop, converged, at a point whose next step predicts a decrease of the cost
            below ``decrement_tol × cost`` (no trial evaluation of that step; the result is that point,
            its ``iterations`` the steps taken). For linear losses the predicted decrease of an undamped
            step is ``½ gᵀ(JᵀJ)⁻¹g``: half the squared distance to the model's minimum in the metric of
            the normal matrix.

        Returns
        -------
        EngineResult
        """
        for name, v, rule, ok in (("damping", damping, "> 0", lambda x: x > 0),
                                  ("damping_shrink", damping_shrink, "in (0, 1]", lambda x: 0 < x <= 1),
                                  ("decrement_tol", decrement_tol, ">= 0", lambda x: x >= 0)):
            if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)) \
                    or not (np.isfinite(v) and ok(v)):
                raise ArgumentError(f"{name} must be a finite number {rule}, got {v!r}")
        with blas_threads():
            return self._solve(fix, values, fixed_items, loss, loss_scale, solver, max_iterations, ftol, xtol, gtol,
                               uncertainty, damping, damping_shrink, decrement_tol)

    def _solve(self, fix, values, fixed_items, loss, loss_scale, solver, max_iterations, ftol, xtol, gtol,
               uncertainty, damping, damping_shrink, decrement_tol):
        if loss not in _LOSSES:
            raise SightlineError(f"unknown loss {loss!r}; known: {', '.join(_LOSSES)}")
        vals = {n: np.array(b.value, float) for n, b in self.blocks.items()}
        if values:
            for k, v in values.items():
                if k not in vals:
                    raise SightlineError(f"unknown block {k!r}")
                vals[k] = np.array(v, float).reshape(vals[k].shape)
        masks, item_masks = self._resolve_fixed(fix, fixed_items)
        layout = _Layout(self, masks, item_masks)
        rJ = None
        if solver == "scipy":
            vals, it, ok, msg = self._solve_scipy(layout, vals, loss, loss_scale, max_iterations, ftol, xtol, gtol)
        elif solver == "lm":
            vals, it, ok, msg, rJ = self._solve_lm(layout, vals, loss, loss_scale, max_iterations, ftol, xtol, gtol,
                                                          damping, damping_shrink, decrement_tol)
        else:
            raise SightlineError(f"unknown solver {solver!r}; known: lm, scipy")
        return self._finish(layout, vals, it, ok, msg, loss, loss_scale, rJ, uncertainty)

    # ------------------------------------------------------------------ helpers
    def _eval(self, vals, with_jac=True, gram=False):
        if gram:
            r, G = self.gram(vals)
            J = ItemGram(G, self.gram_columns)
        else:
            r, J = self.residuals(vals) if with_jac else (self.residuals(vals)[0], None)
        r = np.asarray(r, float).reshape(-1)
        if not np.all(np.isfinite(r)):
            raise DegenerateGeometryError(
                "residuals became non-finite (a point went behind the camera or the model diverged)")
        return r, J

    def _weights(self, r, loss, scale):
        if loss == "linear":
            return None
        s = (r.reshape(-1, self.row_dim) ** 2).sum(1)
        return np.repeat(_irls_weights(s, loss, scale), self.row_dim)

    def _gram_usable(self, L, loss):
        """Whether the LM solve can take the problem's ``gram`` function (see :class:`Problem`)."""
        if self.gram is None or loss != "linear" or not L.schur:
            return False
        n, _, fi = L.item_blocks[0]
        if not fi.all() or not all(bn in self.gram_columns for bn in [g for g, _ in L.global_blocks] + [n]):
            return False
        items = self.row_items[n]
        if not len(items) or np.any(items[1:] < items[:-1]) or items[0] < 0 or items[-1] >= len(fi):
            return False
        counts = np.bincount(items, minlength=len(fi))
        return bool(np.all(counts == counts[0]))

    def _solve_lm(self, L, vals, loss, scale, max_it, ftol, xtol, gtol, damping, damping_shrink, decrement_tol):
        use_gram = self._gram_usable(L, loss)

        def evaluate(v):
            return self._eval(v, gram=use_gram)

        r, J = evaluate(vals)
        w = self._weights(r, loss, scale)
        cost = _robust_cost(r, self.row_dim, loss, scale)
        lam = damping
        nu = 2.0
        it = 0
        msg = "maximum number of iterations reached"
        converged = False
        if L.n_free == 0:
            return vals, 0, True, "nothing to optimise", (r, J)
        while it < max_it:
            it += 1
            rw = r if w is None else r * w
            NE = L.normal_equations(J, rw, w)
            if np.max(np.abs(NE.gradient())) <= gtol * max(1.0, cost):
                converged, msg = True, "gradient below tolerance"
                break
            first = True
            while True:
                try:
                    step = NE.solve(lam)
                except np.linalg.LinAlgError:
                    step = None
                if step is not None and np.all(np.isfinite(step)):
                    pred = NE.predicted_decrease(step, lam)
                    if first and decrement_tol > 0 and pred <= decrement_tol * max(cost, 1e-300):
                        # this point is converged: no step taken, no evaluation
                        return vals, it - 1, True, "predicted decrease below tolerance", (r, J)
                    first = False
                    trial = L.apply(vals, step)
                    try:
                        # the residual function returns its Jacobian anyway; keep it for the next
                        # iteration if the step is accepted (one evaluation per iteration, not two)
                        r_t, J_t = evaluate(trial)
                        cost_t = _robust_cost(r_t, self.row_dim, loss, scale)
                    except DegenerateGeometryError:
                        cost_t = np.inf
                    rho = (cost - cost_t) / pred if pred > 0 else -1.0
                else:
                    rho = -1.0
                if rho > 0:
                    lam *= max(damping_shrink, 1 - (2 * rho - 1) ** 3)
                    nu = 2.0
                    break
                lam *= nu
                nu *= 2
                if lam > 1e16:
                    return vals, it, True, "no further decrease possible", (r, J)
            x_norm = L.norm(vals)
            vals = trial
            dcost = cost - cost_t
            cost = cost_t
            r, J = r_t, J_t
            w = self._weights(r, loss, scale)
            if loss != "linear":
                cost = _robust_cost(r, self.row_dim, loss, scale)
            if dcost <= ftol * max(cost, 1e-300):
                converged, msg = True, "cost change below tolerance"
                break
            if np.linalg.norm(step) <= xtol * (xtol + x_norm):
                converged, msg = True, "step below tolerance"
                break
        return vals, it, converged, msg, (r, J)

    def _solve_scipy(self, L, vals, loss, scale, max_it, ftol, xtol, gtol):
        x0 = L.pack(vals)
        if L.n_free == 0:
            return vals, 0, True, "nothing to optimise"

        def fun(x):
            return self._eval(L.unpack(vals, x), with_jac=False)[0]

        dense = L.n_free < 2000

        def jac(x):
            _, J = self._eval(L.unpack(vals, x))
            Js = L.sparse_jacobian(J)
            return Js.toarray() if dense else Js

        from scipy.optimize import least_squares     # on first use: the Schur LM path needs no scipy (0.4 s CPU)

        res = least_squares(fun, x0, jac=jac, method="trf", loss=loss, f_scale=scale, x_scale="jac",
                            ftol=max(ftol, 1e-15), xtol=max(xtol, 1e-15), gtol=max(gtol, 1e-15),
                            max_nfev=max_it * 10, tr_solver="exact" if dense else "lsmr")
        return L.unpack(vals, res.x), int(res.nfev), bool(res.status > 0), str(res.message)

    def _finish(self, L, vals, it, ok, msg, loss, scale, rJ=None, uncertainty=True):
        r, J = self._eval(vals) if rJ is None else rJ
        m = r.size
        n_obs = m // self.row_dim
        rms = float(np.sqrt(np.sum(r**2) / max(n_obs, 1)))
        dof = m - L.n_free
        sigma = float(np.sqrt(np.sum(r**2) / dof)) if dof > 0 else float("nan")
        w = self._weights(r, loss, scale)
        rw = r if w is None else r * w
        std = {n: np.zeros_like(v) for n, v in vals.items()}
        cov_g = np.zeros((0, 0))
        item_cov = {}
        item_gain, item_cond = {}, {}
        if L.n_free and uncertainty:
            NE = L.normal_equations(J, rw, w)
            cov_g, diag_items, item_full = NE.covariance()
            # inv() of the (Schur-reduced) normal matrix is symmetric only to rounding (1e-10 relative when
            # ill-conditioned); report an exactly symmetric covariance
            cov_g = 0.5 * (cov_g + cov_g.T) * sigma**2
            item_full = [0.5 * (c + np.swapaxes(c, -1, -2)) for c in item_full]
            L.scatter_std(std, np.sqrt(np.maximum(np.diag(cov_g), 0)), diag_items, sigma)
            for (bn, _, _), c in zip(L.item_blocks, item_full):
                item_cov[bn] = c * sigma**2
            if isinstance(NE, _SchurNE):          # the exact factorisation of the joint covariance
                bn = L.item_blocks[0][0]
                item_gain[bn] = np.swapaxes(NE.gain, 1, 2).copy()
                item_cond[bn] = 0.5 * (NE.Vinv + np.swapaxes(NE.Vinv, 1, 2)) * sigma**2
        group_rms = None
        if self.groups is not None:
            e2 = (r.reshape(-1, self.row_dim) ** 2).sum(1)
            ng = int(self.groups.max()) + 1 if self.groups.size else 0
            cnt = np.bincount(self.groups, minlength=ng)
            group_rms = np.sqrt(np.bincount(self.groups, weights=e2, minlength=ng) / np.maximum(cnt, 1))
        res = EngineResult(values=vals, std=std, covariance=cov_g, covariance_names=tuple(L.global_names),
                           residuals=r, rms=rms, group_rms=group_rms, sigma=sigma, cost=0.5 * float(np.sum(r**2)),
                           iterations=it, converged=ok, message=msg, free=tuple(L.free_names()),
                           n_free=L.n_free, item_covariance=item_cov,
                           columns={n: b.columns for n, b in self.blocks.items()},
                           item_gain=item_gain, item_conditional=item_cond)
        return res


def _robust_cost(r, row_dim, loss, scale):
    if loss == "linear":
        return 0.5 * float(np.dot(r, r))
    s = (r.reshape(-1, row_dim) ** 2).sum(1) / scale**2
    if loss == "huber":
        rho = np.where(s <= 1, s, 2 * np.sqrt(s) - 1)
    elif loss == "soft_l1":
        rho = 2 * (np.sqrt(1 + s) - 1)
    else:
        rho = np.log1p(s)
    return 0.5 * scale**2 * float(rho.sum())


class _Layout:
    """Which parameters are free, and how they map to the step vector and the Jacobian."""

    def __init__(self, problem: Problem, masks, item_masks):
        self.p = problem
        self.global_blocks = []   # (name, free column indices)
        self.item_blocks = []     # (name, free column indices, free item mask)
        self.global_names = []
        for n, b in problem.blocks.items():
            free_cols = np.flatnonzero(~masks[n])
            if b.per_item:
                fi = ~item_masks[n]
                if len(free_cols) and fi.any() and len(b.value):
                    self.item_blocks.append((n, free_cols, fi))
            elif len(free_cols):
                self.global_blocks.append((n, free_cols))
                self.global_names += [f"{n}.{b.columns[c]}" for c in free_cols]
        self.n_global = len(self.global_names)
        self.item_offsets = []
        off = self.n_global
        for n, cols, fi in self.item_blocks:
            self.item_offsets.append(off)
            off += int(fi.sum()) * len(cols)
        self.n_free = off
        self.schur = len(self.item_blocks) == 1

    def free_names(self):
        names = list(self.global_names)
        for n, cols, fi in self.item_blocks:
            b = self.p.blocks[n]
            columns = [b.columns[c] for c in cols]
            names += [f"{n}[{k}].{c}" for k in np.flatnonzero(fi).tolist() for c in columns]
        return names

    def pack(self, vals):
        parts = [vals[n][cols] for n, cols in self.global_blocks]
        parts += [vals[n][fi][:, cols].reshape(-1) for n, cols, fi in self.item_blocks]
        return np.concatenate(parts) if parts else np.zeros(0)

    def unpack(self, vals, x):
        out = {k: v.copy() for k, v in vals.items()}
        i = 0
        for n, cols in self.global_blocks:
            out[n][cols] = x[i:i + len(cols)]
            i += len(cols)
        for n, cols, fi in self.item_blocks:
            k = int(fi.sum())
            sub = out[n][fi]
            sub[:, cols] = x[i:i + k * len(cols)].reshape(k, len(cols))
            out[n][fi] = sub
            i += k * len(cols)
        return out

    def apply(self, vals, step):
        return self.unpack(vals, self.pack(vals) + step)

    def norm(self, vals):
        return float(np.linalg.norm(self.pack(vals)))

    def _global_jac(self, J):
        cols = [np.asarray(J[n], float)[:, c] for n, c in self.global_blocks]
        if len(cols) == 1:          # one global block (a camera's intrinsics): its columns are already a new array
            return cols[0]
        m = len(next(iter(J.values())))
        return np.concatenate(cols, axis=1) if cols else np.zeros((m, 0))

    def sparse_jacobian(self, J):
        import scipy.sparse as sp

        G = self._global_jac(J)
        m = G.shape[0]
        mats = [sp.csr_matrix(G)]
        for (n, cols, fi), off in zip(self.item_blocks, self.item_offsets):
            items = self.p.row_items[n]
            pos = np.full(len(fi), -1)
            pos[fi] = np.arange(int(fi.sum()))
            d = len(cols)
            rows = np.repeat(np.arange(m), d)
            it = np.repeat(pos[items], d)
            c = (it * d + np.tile(np.arange(d), m))
            v = np.asarray(J[n], float)[:, cols].reshape(-1)
            keep = it >= 0
            mats.append(sp.csr_matrix((v[keep], (rows[keep], c[keep])), shape=(m, int(fi.sum()) * d)))
        return sp.hstack(mats, format="csr")

    def normal_equations(self, J, rw, w):
        Jw = J if w is None else {k: np.asarray(v) * w[:, None] for k, v in J.items()}
        if self.schur:
            return _SchurNE(self, Jw, rw)
        return _SparseNE(self.sparse_jacobian(Jw), rw, self)

    def scatter_std(self, std, global_std, diag_items, sigma):
        i = 0
        for n, cols in self.global_blocks:
            std[n][cols] = global_std[i:i + len(cols)]
            i += len(cols)
        for (n, cols, fi), d in zip(self.item_blocks, diag_items):
            sub = std[n][fi]
            sub[:, cols] = np.sqrt(np.maximum(d, 0)) * sigma
            std[n][fi] = sub


class _SparseNE:
    """Normal equations solved with a sparse direct factorisation."""

    def __init__(self, Js, r, layout):
        self.layout = layout
        self.J = Js
        self.A = (Js.T @ Js).tocsc()
        self.g = Js.T @ r

    def gradient(self):
        return self.g

    def solve(self, lam):
        import scipy.sparse as sp
        from scipy.sparse.linalg import spsolve

        d = self.A.diagonal()
        self.damping = lam * np.maximum(d, 1e-12 * max(d.max(), 1e-300))
        x = spsolve((self.A + sp.diags(self.damping)).tocsc(), -self.g)
        return np.atleast_1d(x)

    def predicted_decrease(self, step, lam):
        # with (A + D) δ = −g:  −gᵀδ − ½ δᵀAδ = ½ (−gᵀδ + δᵀDδ)
        return float(0.5 * (-step @ self.g + step @ (self.damping * step)))

    def covariance(self):
        A = self.A.toarray()
        try:
            C = np.linalg.inv(A)
        except np.linalg.LinAlgError:
            C = np.linalg.pinv(A)
        L = self.layout
        nG = L.n_global
        diags, fulls = [], []
        for (bn, cols, fi), off in zip(L.item_blocks, L.item_offsets):
            k, d = int(fi.sum()), len(cols)
            idx = off + np.arange(k * d).reshape(k, d)
            full = C[idx[:, :, None], idx[:, None, :]]
            fulls.append(full)
            diags.append(np.einsum("kii->ki", full))
        return C[:nG, :nG], diags, fulls


def _sum_of_products(A, B):
    """``Σ_k A_k B_kᵀ`` of (K, n, d) stacks, as one (n, K d) × (K d, n) product."""
    n = A.shape[1]
    return np.swapaxes(A, 0, 1).reshape(n, -1) @ np.swapaxes(B, 0, 1).reshape(n, -1).T


class _SchurNE:
    """Normal equations with one per-item block eliminated item by item (Schur complement)."""

    def __init__(self, layout: _Layout, J, r):
        n, cols, fi = layout.item_blocks[0]
        if isinstance(J, ItemGram):            # (Problem._gram_usable: every item free, equal rows, grouped)
            self.K, self.d = len(fi), len(cols)
            self._from_gram(layout, J)
            return
        items_all = layout.p.row_items[n]
        pos = np.full(len(fi), -1)
        pos[fi] = np.arange(int(fi.sum()))
        items = pos[items_all]
        keep = items >= 0
        self.K = int(fi.sum())
        d = len(cols)
        self.d = d
        # rows of the free items, grouped by item (the residual functions usually deliver them
        # so already: then nothing is copied)
        idx = None if keep.all() else np.flatnonzero(keep)
        ik = items if idx is None else items[idx]
        if len(ik) > 1 and np.any(ik[1:] < ik[:-1]):
            order = np.argsort(ik, kind="stable")
            idx = order if idx is None else idx[order]
            ik = ik[order]

        def take(a):
            return a if idx is None else a[idx]

        starts = np.searchsorted(ik, np.arange(self.K))
        counts = np.bincount(ik, minlength=self.K)
        nonempty = counts > 0
        nG = layout.n_global
        self.V = np.zeros((self.K, d, d))
        self.W = np.zeros((self.K, nG, d))
        self.gL = np.zeros((self.K, d))
        G = layout._global_jac(J)
        Lj = np.asarray(J[n], float)[:, cols]
        self.U = G.T @ G
        self.gG = G.T @ r
        self._from_blocks(G, Lj, r, idx, take, ik, starts, counts, nonempty)
        # items without any residual: keep them fixed (identity system, zero gradient)
        self.V[~nonempty] = np.eye(d)

    def _from_gram(self, layout, J):
        # U and gG sum the items' products; V, W and gL are each item's, at the free columns (every
        # item has rows, so none is held fixed)
        n, cols, _ = layout.item_blocks[0]
        M = J.gram
        rc = M.shape[-1] - 1
        gcols = np.array([i for bn, gc in layout.global_blocks
                          for i in np.arange(J.columns[bn].start, J.columns[bn].stop)[gc]], dtype=np.int64)
        lcols = np.arange(J.columns[n].start, J.columns[n].stop)[cols]
        X = M.sum(axis=0)
        self.U = X[np.ix_(gcols, gcols)]
        self.gG = X[gcols, rc]
        self.V = M[:, lcols[:, None], lcols]
        self.W = M[:, gcols[:, None], lcols]
        self.gL = M[:, lcols, rc]

    def _from_blocks(self, G, Lj, r, idx, take, ik, starts, counts, nonempty):
        d = self.d
        nG = G.shape[1]
        if len(ik) and self.K * counts.max() <= 2 * len(ik) + 64:
            # each item's rows of [G L r] in one (K, max rows, ·) array (zero-padded where an item
            # has fewer rows), so V, W and gL come from one batched matmul instead of (m, ·, ·)
            # outer products summed by reduceat (several times faster for hundreds of views)
            c = int(counts.max())
            if idx is None and np.all(counts == c):
                A = np.concatenate([G, Lj, r[:, None]], axis=1).reshape(self.K, c, nG + d + 1)
            else:
                slot = np.arange(len(ik)) - starts[ik]
                A = np.zeros((self.K, c, nG + d + 1))
                A[ik, slot, :nG] = take(G)
                A[ik, slot, nG:nG + d] = take(Lj)
                A[ik, slot, -1] = take(r)
            M = np.swapaxes(A, 1, 2)[:, nG:, :] @ A              # (K, d + 1, nG + d + 1)
            self.V[:] = M[:, :d, nG:nG + d]
            self.W[:] = np.swapaxes(M[:, :d, :nG], 1, 2)
            self.gL[:] = M[:, :d, -1]
        elif len(ik):
            Lk, Gk, rk = take(Lj), take(G), take(r)
            st = starts[nonempty]
            self.V[nonempty] = np.add.reduceat(Lk[:, :, None] * Lk[:, None, :], st, axis=0)
            if nG:
                self.W[nonempty] = np.add.reduceat(Gk[:, :, None] * Lk[:, None, :], st, axis=0)
            self.gL[nonempty] = np.add.reduceat(Lk * rk[:, None], st, axis=0)

    def gradient(self):
        return np.concatenate([self.gG, self.gL.reshape(-1)])

    def _solve(self, lam):
        dV = lam * np.maximum(np.einsum("kii->ki", self.V), 1e-300)
        self.damping_items = dV
        Vd = self.V + dV[:, :, None] * np.eye(self.d)
        Vinv = np.linalg.inv(Vd)
        return Vinv

    def solve(self, lam):
        Vinv = self._solve(lam)
        nG = self.U.shape[0]
        WVi = self.W @ Vinv                                   # (K, nG, d)
        self.damping_global = np.zeros(0)
        if nG:
            self.damping_global = lam * np.maximum(np.diag(self.U), 1e-300)
            S = self.U + np.diag(self.damping_global) - _sum_of_products(WVi, self.W)
            rhs = -self.gG + np.einsum("kij,kj->i", WVi, self.gL)
            dG = np.linalg.solve(S, rhs)
        else:
            dG = np.zeros(0)
        dL = np.einsum("kij,kj->ki", Vinv, -self.gL - np.einsum("kij,i->kj", self.W, dG))
        return np.concatenate([dG, dL.reshape(-1)])

    def predicted_decrease(self, step, lam):
        # with (A + D) δ = −g:  −gᵀδ − ½ δᵀAδ = ½ (−gᵀδ + δᵀDδ)
        nG = self.U.shape[0]
        dG, dL = step[:nG], step[nG:].reshape(self.K, self.d)
        gd = dG @ self.gG + np.sum(dL * self.gL)
        dd = dG @ (self.damping_global * dG) + np.sum(self.damping_items * dL * dL)
        return float(0.5 * (-gd + dd))

    def covariance(self):
        Vinv = np.linalg.inv(self.V)
        nG = self.U.shape[0]
        WVi = self.W @ Vinv
        self.Vinv, self.gain = Vinv, WVi              # kept for EngineResult.item_gain / item_conditional
        if nG:
            S = self.U - _sum_of_products(WVi, self.W)
            try:
                Sinv = np.linalg.inv(S)
            except np.linalg.LinAlgError:
                Sinv = np.linalg.pinv(S)
            # per-item: V⁻¹ + V⁻¹ Wᵀ S⁻¹ W V⁻¹ (batched products: a three-operand einsum is 20× slower)
            item = Vinv + np.swapaxes(WVi, 1, 2) @ (Sinv @ WVi)
        else:
            Sinv = np.zeros((0, 0))
            item = Vinv
        return Sinv, [np.einsum("kii->ki", item)], [item]
