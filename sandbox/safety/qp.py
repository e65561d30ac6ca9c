"""The safety QP, paper eq. (5): u_s = argmin 1/2 ||u - u_no||^2 subject to A u >= b.

With the identity Hessian the QP is the Euclidean projection of u_no on a polyhedron in R^3.
Three ways to solve it, cheapest first:

1. u_no already satisfies every row: it is the solution (no solve; also keeps OSQP's polishing
   from printing when no constraint is active).
2. Closed form (`project_few`): the projection on one violated row, or on the intersection of
   a violated row and one other row, accepted only when it satisfies the KKT conditions
   (multipliers >= 0 and every row satisfied), which for this convex QP makes it *the*
   solution.
3. Exact active set (`solve_active_set`): Goldfarb and Idnani's dual method, which with the
   identity Hessian and 3 variables works on at most 3 active rows (KKT systems of at most
   3x3). It reports a dependent row it cannot drop (infeasible rows) or a degenerate active
   set instead of guessing.
4. OSQP, set up once with a fixed sparsity pattern, updated in place and warm started every
   call, at tolerance `eps` with polishing (exact to ~1e-8): when way 3 reports infeasible
   or degenerate, or its answer leaves the box |u_j| <= u_max.

Ways 1 to 3 are `solve_without_osqp`, which the Python kernel (`kernel.py`) calls on every
tick and `_kernel.c` transcribes operation for operation; `SafetyQP.solve` runs all four. OSQP's setup takes its
matrices only as scipy.sparse CSC matrices: that constructor is all that is used of scipy.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
import osqp
import scipy.sparse as sp

#: How a tick's safe input was obtained.
SolvePath = Literal["free", "closed-form", "osqp", "fallback", "active-set", "method"]

_FEASIBILITY_TOL = 1e-9  # [m/s^2] slack accepted on a row by the closed form's KKT check
_DEPENDENT_TOL = 1e-12  # a row is in the active rows' span when |z|^2 <= this (|a|^2 + |N r|^2)
_STATIONARITY_TOL = 1e-20  # |x - u_no - N lambda|^2 accepted, relative to its terms' sizes
ACTIVE_SET_MAX_STEPS = 50  # steps of `solve_active_set` before it calls the set degenerate

#: What `solve_active_set` found.
ActiveSetStatus = Literal["solved", "infeasible", "degenerate"]


class QPFailure(RuntimeError):
    """OSQP returned no usable solution.

    Attributes:
        status: OSQP's status string.
    """

    def __init__(self, status: str) -> None:
        super().__init__(f"OSQP failed: {status}")
        self.status = status


@dataclass(frozen=True)
class QPSolution:
    """Result of one safety QP.

    Attributes:
        u: (3,) safe input [N].
        path: How it was obtained.
    """

    u: tuple[float, float, float]
    path: SolvePath


def _dot(a: Sequence[float], b: Sequence[float]) -> float:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _feasible(
    u: Sequence[float],
    A: Sequence[Sequence[float]],
    b: Sequence[float],
    tol: float = _FEASIBILITY_TOL,
) -> bool:
    ux, uy, uz = u
    for (ax, ay, az), bi in zip(A, b, strict=True):
        if ax * ux + ay * uy + az * uz - bi < -tol:
            return False
    return True


def project_few(
    u_nominal: Sequence[float], A: Sequence[Sequence[float]], b: Sequence[float]
) -> tuple[float, float, float] | None:
    """Exact projection of u_nominal on {u : A u >= b} when at most two rows are active.

    Args:
        u_nominal: (3,) point to project.
        A: n rows (3,), all nonzero.
        b: n bounds.

    Returns:
        The solution, or None when it needs three or more active rows (or the rows are
        degenerate): then ask a general solver.
    """
    ux, uy, uz = u_nominal
    slack = []  # < 0: violated
    violated = []
    for i, ((ax, ay, az), bi) in enumerate(zip(A, b, strict=True)):
        s = ax * ux + ay * uy + az * uz - bi
        slack.append(s)
        if s < 0.0:
            violated.append(i)
    # One active row i: u = u_no + lambda a_i with lambda = -slack_i / |a_i|^2 > 0.
    for i in violated:
        a = A[i]
        lam = -slack[i] / _dot(a, a)
        u = (ux + lam * a[0], uy + lam * a[1], uz + lam * a[2])
        if _feasible(u, A, b):
            return u
    # Two active rows {i, j}, i violated: the 2x2 Gram system for the multipliers.
    for i in violated:
        ai = A[i]
        g_ii, r_i = _dot(ai, ai), -slack[i]
        for j, aj in enumerate(A):
            if j == i:
                continue
            g_ij, g_jj, r_j = _dot(ai, aj), _dot(aj, aj), -slack[j]
            det = g_ii * g_jj - g_ij * g_ij
            if det <= 1e-12 * g_ii * g_jj:  # parallel rows
                continue
            lam_i = (g_jj * r_i - g_ij * r_j) / det
            lam_j = (g_ii * r_j - g_ij * r_i) / det
            if lam_i < 0.0 or lam_j < 0.0:
                continue
            u = (
                ux + lam_i * ai[0] + lam_j * aj[0],
                uy + lam_i * ai[1] + lam_j * aj[1],
                uz + lam_i * ai[2] + lam_j * aj[2],
            )
            if _feasible(u, A, b):
                return u
    return None


def _directions(
    A: Sequence[Sequence[float]], active: Sequence[int], a: Sequence[float]
) -> tuple[list[float], tuple[float, float, float]] | None:
    """Split row `a` over the active rows N (columns): a = N r + z with z orthogonal to them.

    Args:
        A: All rows (3,) [1/kg].
        active: Indices of the 0 to 3 active rows, linearly independent.
        a: The row to split (3,) [1/kg].

    Returns:
        (r, z): r the dual direction [-], one per active row; z the primal direction
        [1/kg] (zero with 3 active rows, which span R^3). None when the active rows' Gram
        determinant says they are (numerically) dependent.
    """
    q = len(active)
    if q == 0:
        return [], (a[0], a[1], a[2])
    if q == 1:
        n = A[active[0]]
        r1 = _dot(n, a) / _dot(n, n)
        return [r1], (a[0] - r1 * n[0], a[1] - r1 * n[1], a[2] - r1 * n[2])
    if q == 2:
        n1, n2 = A[active[0]], A[active[1]]
        g11, g12, g22 = _dot(n1, n1), _dot(n1, n2), _dot(n2, n2)
        c1, c2 = _dot(n1, a), _dot(n2, a)
        det = g11 * g22 - g12 * g12
        if det <= 1e-12 * g11 * g22:
            return None
        r1 = (g22 * c1 - g12 * c2) / det
        r2 = (g11 * c2 - g12 * c1) / det
        return [r1, r2], (
            a[0] - r1 * n1[0] - r2 * n2[0],
            a[1] - r1 * n1[1] - r2 * n2[1],
            a[2] - r1 * n1[2] - r2 * n2[2],
        )
    n1, n2, n3 = A[active[0]], A[active[1]], A[active[2]]
    det = _triple(n1, n2, n3)
    if det * det <= 1e-24 * _dot(n1, n1) * _dot(n2, n2) * _dot(n3, n3):
        return None
    r = [_triple(a, n2, n3) / det, _triple(n1, a, n3) / det, _triple(n1, n2, a) / det]
    return r, (0.0, 0.0, 0.0)


def _triple(a: Sequence[float], b: Sequence[float], c: Sequence[float]) -> float:
    """a . (b x c), the determinant of the columns a, b, c."""
    return (
        a[0] * (b[1] * c[2] - b[2] * c[1])
        + a[1] * (b[2] * c[0] - b[0] * c[2])
        + a[2] * (b[0] * c[1] - b[1] * c[0])
    )


def solve_active_set(
    u_nominal: Sequence[float], A: Sequence[Sequence[float]], b: Sequence[float]
) -> tuple[ActiveSetStatus, tuple[float, float, float] | None]:
    """The exact projection of u_nominal on {u : A u >= b} by Goldfarb and Idnani's dual method.

    It starts at the unconstrained minimum u_nominal with no active row and, while a row is
    violated by more than the closed form's slack (the most violated inactive row p, the
    first of equals), moves along z (a_p's part orthogonal to the active rows) and the dual
    direction r until row p holds (full step: p joins the active set) or an active row's
    multiplier reaches 0 first (partial step: that row leaves, and p is tried again). The
    multipliers stay >= 0 and the active rows independent, so at most 3 are active and every
    system is at most 3x3; the answer satisfies the KKT conditions.

    Args:
        u_nominal: (3,) point to project [N].
        A: n rows (3,), all nonzero [1/kg].
        b: n bounds [m/s^2].

    Returns:
        (status, u): `solved` with the solution u [N]; `infeasible` when a violated row
        depends on the active rows and no active multiplier can give way (no u satisfies
        every row), or `degenerate` (numerically dependent active rows, or more than
        ACTIVE_SET_MAX_STEPS steps), both with u None: then ask a general solver.
    """
    x0, x1, x2 = u_nominal
    active: list[int] = []
    lam: list[float] = []  # the active rows' multipliers, >= 0
    steps = 0
    while True:
        p, worst = -1, -_FEASIBILITY_TOL
        for i, ((ax, ay, az), bi) in enumerate(zip(A, b, strict=True)):
            if i in active:
                continue
            s = ax * x0 + ay * x1 + az * x2 - bi
            if s < worst:
                p, worst = i, s
        if p < 0:  # the active rows hold with equality, unless rounding spoilt them
            for i in active:
                (ax, ay, az), bi = A[i], b[i]
                if abs(ax * x0 + ay * x1 + az * x2 - bi) > _FEASIBILITY_TOL:
                    return "degenerate", None
            # and x - u_nominal = sum lambda_j a_j (stationarity), up to rounding
            d0, d1, d2 = x0 - u_nominal[0], x1 - u_nominal[1], x2 - u_nominal[2]
            size = d0 * d0 + d1 * d1 + d2 * d2
            for i, lj in zip(active, lam, strict=True):
                a = A[i]
                d0, d1, d2 = d0 - lj * a[0], d1 - lj * a[1], d2 - lj * a[2]
                size += lj * lj * _dot(a, a)
            if d0 * d0 + d1 * d1 + d2 * d2 > _STATIONARITY_TOL * size:
                return "degenerate", None
            return "solved", (x0, x1, x2)
        ap = A[p]
        lam_p = 0.0
        while True:  # until row p is added
            steps += 1
            if steps > ACTIVE_SET_MAX_STEPS:
                return "degenerate", None
            split = _directions(A, active, ap)
            if split is None:
                return "degenerate", None
            r, z = split
            t_dual, k = math.inf, -1  # the largest step keeping the multipliers >= 0
            for j, rj in enumerate(r):
                if rj > 0.0:
                    t = lam[j] / rj
                    if t < t_dual:
                        t_dual, k = t, j
            zz = z[0] * ap[0] + z[1] * ap[1] + z[2] * ap[2]
            size = _dot(ap, ap)  # |a_p|^2 + sum |r_j n_j|^2: the terms z was computed from
            for j, rj in enumerate(r):
                n = A[active[j]]
                size += rj * rj * _dot(n, n)
            if zz <= _DEPENDENT_TOL * size:  # a_p in the active rows' span, up to rounding
                if k < 0:
                    return "infeasible", None
                t = t_dual
            else:
                t_full = -(ap[0] * x0 + ap[1] * x1 + ap[2] * x2 - b[p]) / zz
                if t_full <= t_dual:  # full step: row p holds, and joins
                    x0, x1, x2 = x0 + t_full * z[0], x1 + t_full * z[1], x2 + t_full * z[2]
                    lam = [lj - t_full * rj for lj, rj in zip(lam, r, strict=True)]
                    active.append(p)
                    lam.append(lam_p + t_full)
                    break
                t = t_dual
                x0, x1, x2 = x0 + t * z[0], x1 + t * z[1], x2 + t * z[2]
            # partial step: active row k's multiplier reaches 0, and it leaves
            lam = [lj - t * rj for lj, rj in zip(lam, r, strict=True)]
            lam_p += t
            del active[k], lam[k]


def solve_without_osqp(
    u_nominal: Sequence[float],
    A: Sequence[Sequence[float]],
    b: Sequence[float],
    *,
    u_max: float | None,
    fast_path: bool,
) -> QPSolution | None:
    """Ways 1 to 3 of the module docstring: u_no when it is safe, the closed form, the
    active set.

    Args:
        u_nominal: (3,) nominal input u_no [N].
        A: The rows in force (3,) [1/kg].
        b: Their bounds [m/s^2].
        u_max: Optional bound on each component of u [N].
        fast_path: Try the closed form (`project_few`), then the active set
            (`solve_active_set`).

    Returns:
        The solution (path `free`, `closed-form` or `active-set`), or None when OSQP must
        decide (the active set reported infeasible or degenerate rows, or a solution is
        outside the box).
    """
    in_box = u_max is None or max(map(abs, u_nominal)) <= u_max
    if in_box and _feasible(u_nominal, A, b, tol=0.0):
        ux, uy, uz = u_nominal  # 3 values: _feasible read them
        return QPSolution((ux, uy, uz), "free")
    if fast_path and A:
        u = project_few(u_nominal, A, b)
        if u is not None and (u_max is None or max(map(abs, u)) <= u_max):
            return QPSolution(u, "closed-form")
        if u is None:
            _status, u = solve_active_set(u_nominal, A, b)
            if u is not None and (u_max is None or max(map(abs, u)) <= u_max):
                return QPSolution(u, "active-set")
    return None


class SafetyQP:
    """The QP of eq. (5) over barrier rows and an optional box |u_j| <= u_max.

    Rows can be switched off (a held object's boundary) without touching the sparsity
    pattern: their lower bound becomes -inf. OSQP is set up once per number of rows, with
    `n_rows` first; a tick with another number of rows (the physical barriers in force
    vary) gets a problem of its own, set up once and kept.

    Args:
        n_rows: Number of barrier rows (boundaries) of the first problem.
        u_max: Optional bound on each component of u [N].
        eps: OSQP absolute and relative tolerance.
        fast_path: Try `project_few` before OSQP.
    """

    def __init__(
        self, n_rows: int, *, u_max: float | None = None, eps: float = 1e-8, fast_path: bool = True
    ) -> None:
        self.n_rows = n_rows
        self.u_max = u_max
        self.fast_path = fast_path
        self.eps = eps
        self._problems: dict[int, _Problem] = {}
        if n_rows:
            self._problem(n_rows)
        self.osqp_calls = 0

    def _problem(self, n_rows: int) -> _Problem:
        problem = self._problems.get(n_rows)
        if problem is None:
            problem = self._problems[n_rows] = _Problem(n_rows, self.u_max, self.eps)
        return problem

    def solve(
        self,
        u_nominal: Sequence[float],
        A: Sequence[Sequence[float]],
        b: Sequence[float],
        enabled: Sequence[bool] | None = None,
        *,
        force_osqp: bool = False,
    ) -> QPSolution:
        """Solve the QP for one tick.

        Args:
            u_nominal: (3,) nominal input u_no [N].
            A: The rows (3,).
            b: Their bounds.
            enabled: A flag per row, of the rows in force; None: all.
            force_osqp: Skip the shortcuts (used to check them against OSQP).

        Returns:
            The safe input.

        Raises:
            QPFailure: OSQP found no solution (infeasible rows, iteration limit).
        """
        if enabled is None or all(enabled):
            A_on, b_on = A, b
        else:
            A_on = [a for a, on in zip(A, enabled, strict=True) if on]
            b_on = [bi for bi, on in zip(b, enabled, strict=True) if on]
        if not force_osqp:
            solution = solve_without_osqp(
                u_nominal, A_on, b_on, u_max=self.u_max, fast_path=self.fast_path
            )
            if solution is not None:
                return solution
        u_no = np.array(u_nominal, dtype=float)
        if not len(A):  # no rows: only the box, if any
            u = u_no if self.u_max is None else np.clip(u_no, -self.u_max, self.u_max)
            return QPSolution(tuple(u.tolist()), "free")
        self.osqp_calls += 1
        return self._problem(len(A)).solve(u_no, A, b, enabled)


class _Problem:
    """One OSQP problem over `n_rows` rows and the box, set up once, updated in place and
    warm started."""

    def __init__(self, n_rows: int, u_max: float | None, eps: float) -> None:
        self.n_rows, self.u_max = n_rows, u_max
        n_box = 3 if u_max is not None else 0
        # A: (n_rows + n_box, 3) in CSC, every barrier entry stored (the rows are dense and
        # change every tick), then column j's box entry 1 at row n_rows + j.
        column_rows = np.arange(n_rows)
        indices = np.concatenate(
            [np.append(column_rows, n_rows + j) if n_box else column_rows for j in range(3)]
        )
        indptr = np.arange(4) * (n_rows + (1 if n_box else 0))
        self._Ax = np.ones(indices.size)
        A0 = sp.csc_matrix((self._Ax.copy(), indices, indptr), shape=(n_rows + n_box, 3))
        self._lower = np.full(n_rows + n_box, -np.inf)
        self._upper = np.full(n_rows + n_box, np.inf)
        if u_max is not None:  # the n_box rows
            self._lower[n_rows:] = -u_max
            self._upper[n_rows:] = u_max
        self._solver = osqp.OSQP()
        self._solver.setup(
            sp.csc_matrix((np.ones(3), np.arange(3), np.arange(4)), shape=(3, 3)),  # P = I
            np.zeros(3),
            A0,
            self._lower,
            self._upper,
            eps_abs=eps,
            eps_rel=eps,
            polishing=True,
            warm_starting=True,
            verbose=False,
            max_iter=10000,
        )

    def solve(
        self,
        u_no: np.ndarray,
        A: Sequence[Sequence[float]],
        b: Sequence[float],
        enabled: Sequence[bool] | None,
    ) -> QPSolution:
        n = self.n_rows
        A_all = np.array(A, dtype=float).reshape(n, 3)
        b_all = np.array(b, dtype=float)
        if enabled is not None:
            on = np.array(enabled, dtype=bool)
            A_all[~on] = 1.0  # off rows keep a nonzero pattern and an infinite lower bound
            b_all[~on] = -np.inf
        if self.u_max is None:
            self._Ax[:] = A_all.T.ravel()  # CSC stores column by column
        else:
            self._Ax.reshape(3, n + 1)[:, :n] = A_all.T  # each column: n rows, then its box 1
        self._lower[:n] = b_all
        self._solver.update(q=-u_no, Ax=self._Ax, l=self._lower)
        result = self._solver.solve(raise_error=False)  # statuses are checked below
        u = np.array(result.x, dtype=float)
        if result.info.status_val != osqp.SolverStatus.OSQP_SOLVED or not np.all(np.isfinite(u)):
            raise QPFailure(result.info.status)
        finite = np.isfinite(b_all)
        violation = float(np.max(b_all[finite] - A_all[finite] @ u, initial=0.0))
        scale = max(1.0, float(np.max(np.abs(b_all[finite]), initial=1.0)))
        if violation > 1e-6 * scale:
            raise QPFailure(f"{result.info.status}, but a row is violated by {violation:.3g}")
        return QPSolution(tuple(u.tolist()), "osqp")
