"""Propagation of joint quantization error to operational space (eqs. 10-24).

Linearizing the forward kinematics, ``x_hat - x ~= J e`` (eq. 15). Every function here is
vectorized: Jacobians come as arrays of shape (N, m, n) for N configurations.

The linearization is checked rather than assumed: :func:`linearization_check` bounds the
neglected second-order term ``1/2 e^T H_j e`` over the error box and compares it with the
first-order bound.
"""

from dataclasses import dataclass
from functools import lru_cache

import casadi as ca
import numpy as np

from toolbox.analysis.batch import BatchFunction
from toolbox.analysis.joint_space import resolution_vector


def _jac(J):
    J = np.asarray(J, dtype=float)
    return J[None] if J.ndim == 2 else J


def worst_case_bounds(J, resolutions):
    """First-order worst-case operational error, ``|x~_j| <= sum_i |J_ji| Delta_i / 2`` (eq. 16).

    Parameters
    ----------
    J : array_like, shape (m, n) or (N, m, n)
        Jacobian(s) [m/rad or m/m].
    resolutions : array_like, shape (n,)
        Quantization intervals Delta_i [rad or m].

    Returns
    -------
    ndarray, shape (N, m)
        Bounds [m].
    """
    return np.abs(_jac(J)) @ (resolution_vector(resolutions) / 2.0)


def covariance(J, joint_covariance):
    """Operational error covariance ``J Sigma J^T`` (eq. 19), shape (N, m, m)."""
    J = _jac(J)
    return J @ np.asarray(joint_covariance, dtype=float) @ np.swapaxes(J, -1, -2)


def sigmas(J, joint_covariance):
    """Standard deviation of each operational coordinate's error (eq. 20), shape (N, m)."""
    return np.sqrt(np.einsum("kjj->kj", covariance(J, joint_covariance)))


def sigma_expression(kinematics, joint_covariance):
    """The symbolic ``q -> sqrt(diag(J Sigma J^T))`` of the kinematics' Jacobian.

    The joint covariance's structural zeros are dropped and common subexpressions merged
    (the Jacobian's entries repeat ``sin``/``cos`` of the same angles).

    Parameters
    ----------
    kinematics : toolbox.models.kinematics.Kinematics
    joint_covariance : array_like, shape (n, n)
        Joint error covariance [rad^2 or m^2].

    Returns
    -------
    casadi.Function
        ``pqn_sigmas``: configuration (n,) -> sigmas (m,) [m], an SX function.
    """
    return _sigma_expression(kinematics.fk, np.asarray(joint_covariance, dtype=float))


def _sigma_expression(fk, S):
    q = ca.SX.sym("q", fk.nnz_in(0))
    J = ca.jacobian(fk(q), q)
    var = ca.sum2((J @ ca.sparsify(ca.DM(S))) * J)
    return ca.Function("pqn_sigmas", [q], [ca.cse(ca.sqrt(var))], ["q"], ["sigma"])


def sigma_function(kinematics, joint_covariance, exact=False):
    """``q -> sigma`` of every operational coordinate, for many configurations at once.

    :func:`sigma_expression` evaluated by :class:`toolbox.analysis.batch.BatchFunction`
    (compiled C over all configurations, or numpy without a C compiler): the same for every
    robot, ``expressions`` kinematics included. Built once per forward map, covariance and
    ``exact`` (cached; the compiled library also across processes, in the build cache).

    Parameters
    ----------
    kinematics : toolbox.models.kinematics.Kinematics
    joint_covariance : array_like, shape (n, n)
        Joint error covariance [rad^2 or m^2].
    exact : bool, optional
        Compiled, use the C library's scalar sine and cosine, so that the sigmas are
        CasADi's own evaluation's to the bit; by default glibc's vector ones where
        available (the last bits may differ, see ``BatchFunction``'s ``vector_trig``).

    Returns
    -------
    BatchFunction
        Called with configurations of shape (N, n); returns ``[sigmas]`` of shape (N, m) [m].
    """
    S = np.asarray(joint_covariance, dtype=float)
    # the serialized forward map identifies it exactly (every constant to the bit)
    return _sigma_function(kinematics.fk.serialize(), S.tobytes(), S.shape, bool(exact))


@lru_cache(maxsize=64)
def _sigma_function(fk, covariance, shape, exact):
    S = np.frombuffer(covariance, dtype=float).reshape(shape)
    return BatchFunction(_sigma_expression(ca.Function.deserialize(fk), S), exact=exact)


def sigma_grid(kinematics, q, joint_covariance, exact=False):
    """PQN standard deviation of each operational coordinate over many configurations.

    Equal to ``sigmas(kinematics.jacobian(q), joint_covariance)`` up to rounding, without
    the Jacobians as an intermediate (see :func:`sigma_function`).

    Parameters
    ----------
    kinematics : toolbox.models.kinematics.Kinematics
    q : array_like, shape (N, n)
        Configurations [rad or m].
    joint_covariance : array_like, shape (n, n)
        Joint error covariance [rad^2 or m^2].
    exact : bool, optional
        See :func:`sigma_function`.

    Returns
    -------
    ndarray, shape (N, m)
        Sigmas [m].
    """
    q = np.atleast_2d(np.asarray(q, dtype=float))
    if q.ndim != 2 or q.shape[1] != kinematics.n:
        raise ValueError(f"q: expected configurations of shape (N, {kinematics.n}), found "
                         f"shape {q.shape}")
    return sigma_function(kinematics, joint_covariance, exact)(q)[0]


def a_coefficients(J):
    """Coefficients ``a_i = (J_i J_i^T)(j, j) = J_ji^2`` of eqs. (22)-(24).

    ``sigma_{x_j}^2 = sum_i a_i Delta_i^2 / 12`` for independent joint errors; ``a`` shows
    which encoder dominates each coordinate's error.

    Returns
    -------
    ndarray, shape (N, m, n)
    """
    return _jac(J) ** 2


@dataclass(frozen=True)
class LinearizationCheck:
    """Size of the neglected second-order term against the first-order bound.

    Attributes
    ----------
    first_order : ndarray, shape (N, m)
        ``sum_i |J_ji| Delta_i / 2`` [m].
    second_order : ndarray, shape (N, m)
        Bound on ``|1/2 e^T H_j e|`` over the box ``|e_i| <= Delta_i / 2`` [m].
    bias : ndarray, shape (N, m)
        PQN mean of the second-order term, ``1/2 sum_i H_jii Delta_i^2 / 12`` [m]: the
        curvature makes the operational error slightly biased.
    ratio : ndarray, shape (N, m)
        ``second_order / first_order`` (inf where the first-order bound is 0).
    valid : bool
        Whether ``ratio <= rtol`` everywhere.
    rtol : float
    """

    first_order: np.ndarray
    second_order: np.ndarray
    bias: np.ndarray
    ratio: np.ndarray
    valid: bool
    rtol: float

    def message(self):
        worst = float(np.max(self.ratio))
        if self.valid:
            return (f"linearization valid: second-order term at most {worst:.2e} of the "
                    f"first-order bound (threshold {self.rtol:g})")
        return (f"linearization NOT valid: second-order term up to {worst:.2e} of the "
                f"first-order bound (threshold {self.rtol:g}); use a finer encoder model or "
                f"the exact forward kinematics (Monte Carlo)")


def linearization_check(kinematics, q, resolutions, rtol=1e-2):
    """Bound the second-order Taylor term of the forward kinematics over the error box.

    Parameters
    ----------
    kinematics : toolbox.models.kinematics.Kinematics
    q : array_like, shape (n,) or (N, n)
        Configurations [rad or m].
    resolutions : array_like, shape (n,)
        Quantization intervals Delta_i [rad or m].
    rtol : float
        Largest acceptable ratio of second- to first-order term.

    Returns
    -------
    LinearizationCheck
    """
    delta = resolution_vector(resolutions)
    half = delta / 2.0
    J = kinematics.jacobian(q)
    H = kinematics.hessians(q)  # (N, m, n, n)
    first = worst_case_bounds(J, delta)
    # |1/2 e^T H e| <= 1/2 sum_ik |H_ik| |e_i| |e_k| over the box
    second = 0.5 * np.einsum("kjab,a,b->kj", np.abs(H), half, half)
    bias = 0.5 * np.einsum("kjaa,a->kj", H, delta**2 / 12.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(first > 0, second / first, np.where(second > 0, np.inf, 0.0))
    return LinearizationCheck(first, second, bias, ratio, bool(np.all(ratio <= rtol)), rtol)
