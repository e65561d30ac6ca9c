"""The safety QP, paper eq. (5): u_s = argmin 1/2 ||u - u_no||^2 subject to A u >= b.

With the identity Hessian the QP is the Euclidean projection of u_no on a polyhedron in R^3.
Three ways to solve it, cheapest first:

1. u_no already satisfies every row: it is the solution (no solve; also keeps OSQP's polishing
   from printing when no constraint is active).
2. Closed form (`project_few`): the projection on one violated row, or on the intersection of
   a violated row and one other row, accepted only when it satisfies the KKT conditions
   (multipliers >= 0 and every row satisfied), which for this convex QP makes it *the*
   solution.
3. OSQP, set up once with a fixed sparsity pattern, updated in place and warm started every
   call, at tolerance `eps` with polishing (exact to ~1e-8).

Ways 1 and 2 are `solve_without_osqp`, which the Python kernel (`kernel.py`) calls on every
tick and `_kernel.c` transcribes; `SafetyQP.solve` runs all three. OSQP's setup takes its
matrices only as scipy.sparse CSC matrices: that constructor is all that is used of scipy.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
import osqp
import scipy.sparse as sp

#: How a tick's safe input was obtained.
SolvePath = Literal["free", "closed-form", "osqp", "fallback"]

_FEASIBILITY_TOL = 1e-9  # [m/s^2] slack accepted on a row by the closed form's KKT check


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
    u: Sequence[float], A: Sequence[Sequence[float]], b: Sequence[float],
    tol: float = _FEASIBILITY_TOL,
) -> bool:  # fmt: skip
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


def solve_without_osqp(
    u_nominal: Sequence[float], A: Sequence[Sequence[float]], b: Sequence[float], *,
    u_max: float | None, fast_path: bool,
) -> QPSolution | None:  # fmt: skip
    """Ways 1 and 2 of the module docstring: u_no when it is safe, else the closed form.

    Args:
        u_nominal: (3,) nominal input u_no [N].
        A: The rows in force (3,) [1/kg].
        b: Their bounds [m/s^2].
        u_max: Optional bound on each component of u [N].
        fast_path: Try the closed form (`project_few`).

    Returns:
        The solution (path `free` or `closed-form`), or None when OSQP must decide.
    """
    in_box = u_max is None or max(map(abs, u_nominal)) <= u_max
    if in_box and _feasible(u_nominal, A, b, tol=0.0):
        ux, uy, uz = u_nominal  # 3 values: _feasible read them
        return QPSolution((ux, uy, uz), "free")
    if fast_path and A:
        u = project_few(u_nominal, A, b)
        if u is not None and (u_max is None or max(map(abs, u)) <= u_max):
            return QPSolution(u, "closed-form")
    return None


class SafetyQP:
    """The QP of eq. (5) over `n_rows` barrier rows and an optional box |u_j| <= u_max.

    Rows can be switched off (a held object's boundary) without touching the sparsity
    pattern: their lower bound becomes -inf.

    Args:
        n_rows: Number of barrier rows (boundaries).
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
        self._solver: osqp.OSQP | None = None
        if n_rows:
            self._solver = osqp.OSQP()
            self._solver.setup(
                sp.csc_matrix((np.ones(3), np.arange(3), np.arange(4)), shape=(3, 3)),  # P = I
                np.zeros(3), A0, self._lower, self._upper,
                eps_abs=eps, eps_rel=eps, polishing=True, warm_starting=True, verbose=False,
                max_iter=10000,
            )  # fmt: skip
        self.osqp_calls = 0

    def solve(
        self, u_nominal: Sequence[float], A: Sequence[Sequence[float]], b: Sequence[float],
        enabled: Sequence[bool] | None = None, *, force_osqp: bool = False,
    ) -> QPSolution:  # fmt: skip
        """Solve the QP for one tick.

        Args:
            u_nominal: (3,) nominal input u_no [N].
            A: n_rows rows (3,).
            b: n_rows bounds.
            enabled: n_rows flags of the rows in force; None: all.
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
        return self._solve_osqp(u_nominal, A, b, enabled)

    def _solve_osqp(
        self, u_nominal: Sequence[float], A: Sequence[Sequence[float]], b: Sequence[float],
        enabled: Sequence[bool] | None,
    ) -> QPSolution:  # fmt: skip
        u_no = np.array(u_nominal, dtype=float)
        if self._solver is None:  # no rows: only the box, if any
            u = u_no if self.u_max is None else np.clip(u_no, -self.u_max, self.u_max)
            return QPSolution(tuple(u.tolist()), "free")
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
        self.osqp_calls += 1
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
