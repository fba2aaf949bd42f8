"""Joint impedance gains of the MuJoCo plant for a new arm, and the rule they must meet.

The dynamic plant (``docs/harness.md``, "Low-level controller") drives each
joint with ``tau = M qdd_ref + bias + K_N (q_ref - q) + K_D (qd_ref - qd)``,
so the joint errors obey ``M e'' + K_D e' + K_N e = 0``.  The rule a robot's
default gains must meet, at a nominal configuration:

- the natural frequencies ``sqrt(eig(M^-1 K_N))`` well above the task loop's
  gains (k1 = k2 = 5 /s in the shipped scenarios), so that the joints settle
  faster than the task moves;
- ``dt * eig(M^-1 K_D)`` well below 2, the stability limit of a damping
  torque held over ``dt`` (1 ms).

The LWR4+ uses Table I's K_N2, K_D2 as they are.  For another arm,
:func:`impedance_gains` designs them: each joint gets a critically damped
impedance of natural frequency ``omega`` on the inertia it moves, taken as
the geometric mean of ``M_ii`` (the other joints held) and ``1 / (M^-1)_ii``
(the other joints free).  The mean keeps both the lightly coupled wrist
joints and the shoulder joints 1 and 3, whose axes nearly align at small
q2 (a mode of little inertia), inside the rule; :func:`impedance_modes`
evaluates it.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg

#: Natural frequency (rad/s) of the designed joints: six times the task gains k1 = k2 = 5 /s.
OMEGA = 30.0
#: Damping ratio of the designed joints.
ZETA = 1.0


def _two_digits(values: np.ndarray) -> np.ndarray:
    return np.array([float(f"{v:.2g}") for v in values])


def impedance_gains(
    M: np.ndarray, omega: float = OMEGA, zeta: float = ZETA
) -> tuple[np.ndarray, np.ndarray]:
    """Diagonal gains ``(K_N, K_D)`` for the joint-space inertia ``M``, two significant digits.

    Units: Nm/rad, Nm s/rad.

    ``K_N,i = omega^2 m_i`` and ``K_D,i = 2 zeta omega m_i`` with
    ``m_i = sqrt(M_ii / (M^-1)_ii)``.
    """
    M = np.asarray(M, dtype=float)
    m = np.sqrt(np.diag(M) / np.diag(np.linalg.inv(M)))
    return _two_digits(omega**2 * m), _two_digits(2 * zeta * omega * m)


def impedance_modes(
    M: np.ndarray, kp: np.ndarray, kd: np.ndarray, dt: float
) -> tuple[np.ndarray, float]:
    """Natural frequencies ``sqrt(eig(M^-1 K_N))`` and ``dt * max eig(M^-1 K_D)``.

    The frequencies in rad/s, ascending.
    """
    M = np.asarray(M, dtype=float)
    stiffness = scipy.linalg.eigh(np.diag(kp), M, eigvals_only=True)
    damping = scipy.linalg.eigh(np.diag(kd), M, eigvals_only=True)
    return np.sqrt(stiffness), float(dt * damping.max())
