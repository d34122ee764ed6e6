"""Common interface of every lifted QCQP formulation (paper 000 eq 4-7).

A lifter names the blocks of the lifted vector ``x`` (homogenizing block ``"h"`` of size 1, value
1), maps a state ``theta`` to ``x(theta)``, builds the cost matrix ``Q`` so that
``x^T Q x`` equals the problem's cost, and lists the *primary* constraints ``<A_i, x x^T> = 0``
plus the homogenization ``<A0, x x^T> = 1``. Redundant constraints come from elsewhere
(analytic sets in the lifter modules, learned templates in ``autotight_ros.learning``).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from autotight_ros.kernels.roundoff import cost_terms
from autotight_ros.linalg.svec import vech, vech_inv  # noqa: F401  (re-exported helpers)
from autotight_ros.linalg.sym_sparse import sym_csr

HOMOGENIZATION = "h"


class Lifter(ABC):
    """Base class: variable bookkeeping shared by all formulations."""

    name: str = "lifter"

    def __init__(self, var_dims: dict[str, int], param_dims: dict[str, int] | None = None):
        if HOMOGENIZATION not in var_dims or var_dims[HOMOGENIZATION] != 1:
            raise ValueError('a lifter needs a homogenizing block "h" of size 1')
        if any(int(d) <= 0 for d in var_dims.values()):
            raise ValueError(f"block sizes must be positive: {var_dims}")
        self.var_dims: dict[str, int] = {k: int(v) for k, v in var_dims.items()}
        self.param_dims: dict[str, int] = dict(param_dims or {})

    # ----------------------------------------------------------------- bookkeeping
    @property
    def dim(self) -> int:
        """Length of the lifted vector x."""
        return sum(self.var_dims.values())

    def var_slices(self) -> dict[str, slice]:
        """Slice of each named block in x, in order."""
        out, start = {}, 0
        for key, size in self.var_dims.items():
            out[key] = slice(start, start + size)
            start += size
        return out

    def index(self, block: str, k: int = 0) -> int:
        """Position in x of entry k of a named block."""
        sl = self.var_slices()[block]
        if not 0 <= k < sl.stop - sl.start:
            raise IndexError(f"block {block!r} has no entry {k}")
        return sl.start + k

    @property
    def h_index(self) -> int:
        return self.index(HOMOGENIZATION)

    def get_A0(self) -> sp.csr_matrix:
        """Homogenization <A0, X> = 1, i.e. h^2 = 1."""
        return sym_csr({(self.h_index, self.h_index): 1.0}, self.dim)

    def sample_x(self, rng: np.random.Generator) -> np.ndarray:
        """Lifted vector of a random feasible state (for constraint learning)."""
        return self.lift(self.sample_theta(rng))

    def sample_parameters(self, rng: np.random.Generator) -> dict[str, np.ndarray]:
        """Random known parameters (empty when the constraints do not depend on any)."""
        return {}

    def constraint_violation(self, x: np.ndarray, mats) -> np.ndarray:
        """Values <A, x x^T> = x^T A x for each matrix (0 for satisfied primary constraints)."""
        x = np.asarray(x, dtype=float)
        return np.array([float(x @ (A @ x)) for A in mats])

    def normalise_h(self, x: np.ndarray) -> np.ndarray:
        """Divide x by its homogenizing entry (sign and scale of an SDP column)."""
        x = np.asarray(x, dtype=float).reshape(-1)
        if len(x) != self.dim:
            raise ValueError(f"x has length {len(x)}, lifter {self.name} needs {self.dim}")
        h = x[self.h_index]
        if not np.isfinite(h) or abs(h) < 1e-12:
            raise ValueError("homogenizing entry of x is zero or non-finite; cannot extract")
        return x / h

    # ----------------------------------------------------------------- per formulation
    @abstractmethod
    def lift(self, theta) -> np.ndarray:
        """x(theta) with x[h] = 1."""

    @abstractmethod
    def sample_theta(self, rng: np.random.Generator):
        """Random feasible state."""

    @abstractmethod
    def get_A_primary(self) -> list[sp.csr_matrix]:
        """Primary constraints <A, X> = 0 (A0 not included)."""

    @abstractmethod
    def get_Q(self, measurements) -> np.ndarray:
        """Symmetric cost matrix with x^T Q x equal to the problem's cost."""

    @abstractmethod
    def theta_from_x(self, x):
        """State from a (possibly unnormalised, slightly infeasible) lifted vector."""

    @abstractmethod
    def simulate(self, rng: np.random.Generator, noise, **kw):
        """(theta_gt, measurements) of a random noisy instance."""


#: unit round-off of IEEE double (round to nearest): fl(a op b) = (a op b)(1 + d), |d| <= U
UNIT_ROUNDOFF = 2.0**-53


def gamma(k: int) -> float:
    """gamma_k = k u / (1 - k u): bound of |prod (1 + d_i)^(+-1) - 1| over k rounded operations
    (Higham, Accuracy and Stability of Numerical Algorithms, lemma 3.1)."""
    ku = k * UNIT_ROUNDOFF
    return ku / (1.0 - ku)


_ONE_GAMMA_4 = 1.0 + gamma(4)


@dataclass(frozen=True)
class CostRoundoff:
    """Forward error of building Q in floating point (docs/certificate-radius.md, "Round-off of
    building Q"): for every lifted x and the exact cost f of the raw data,
    ``|sqrt(f_c(x)) - sqrt(f(x))| <= gamma_data sqrt(sigma) |x|`` (f_c: rows from the rounded
    conditioned data, exact sums) and ``|x^T Q x - f_c(x)| <= gamma_q sigma |x|^2`` (Q as
    computed), where ``sigma >= lambda_max(P)``, P = sum_k |B_k|^T |W_k| |B_k| the cost built
    from the absolute values of the rows (caller's units of Q)."""

    sigma: float
    gamma_data: float
    gamma_q: float

    def terms(self, q_scale: float, cost_n: float, B: float) -> tuple[float, float]:
        """(cost_up_n, allowance_n) in conditioned units (Q / q_scale), given the computed cost
        ``cost_n = x_hat^T Qn x_hat`` and ``B >= |x|^2`` of x_hat and of every global minimiser:
        f(x_hat) <= cost_up_n and f* >= (min over the feasible set of x^T Qn x) - allowance_n."""
        return cost_terms(  # the formula's one home (kernels.roundoff)
            self.sigma, self.gamma_data, self.gamma_q, _ONE_GAMMA_4, q_scale, cost_n, B
        )
