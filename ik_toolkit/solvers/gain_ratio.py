"""Levenberg–Marquardt damping driven by the previous step's gain ratio.

A step v at q predicts, at first order, the tasks' weighted squared residual at q ⊕ v·dt:

    m̂ = Σ ‖√W (r + J v·dt)‖²,   against   m = Σ ‖√W r‖²  at q   (r in task units, W the weights).

The next step, evaluated at q ⊕ v·dt anyway, reads the merit m_now there and the gain ratio

    ρ = (m − m_now) / (m − m̂)        (actual over predicted reduction)

and updates the damping λ of ‖v‖² as a Levenberg–Marquardt trust region does (Nielsen's
rule, as in Madsen, Nielsen & Tingleff, "Methods for non-linear least squares problems", 2004):

    ρ > 0:  λ ← max(λ₀, λ · max(1/3, 1 − (2ρ − 1)³)),  ν ← 2
    ρ ≤ 0:  λ ← max(λ, λ_start) · ν,                    ν ← 2ν

except that at λ = λ₀ (the configured damping) a step that lowered the merit changes nothing:
λ leaves λ₀ only after a step that raised it. Where the linear model holds λ stays λ₀, so
reachable targets are solved as with a fixed damping. At a singular boundary facing a target
out of reach, the step overshoots (ρ ≤ 0) and, with velocity limits, would swing the joints
from one limit to the other at every step; λ grows until the step stops overshooting.

The ratio is read only where it means something: when this step starts where the previous one
led (the configuration it returned, or one within a tenth of that step from it: the measured
configuration of a robot that followed it), and with the same target objects (a new target
is a new problem: λ starts over from λ₀; in-place edits of a target array are not seen).
Also only when the step expected to stop short of its tasks (m̂ > m/4: a step that expects to
meet them leaves only the second-order error of integration, which the next step removes), and
when the predicted reduction is more than a fraction of m and than round-off (near a
stationary point ρ is noise: λ is kept).
"""

from __future__ import annotations

import numpy as np

_HOLD = 1e-6       # predicted reductions below this fraction of m: ρ is not read, λ is kept
_ROUNDOFF = 1e-16  # ... or below this merit (a residual of 1e-8 at unit weight: an exact level's round-off)
_MET = 0.25        # a step predicting m̂ ≤ _MET · m expects to meet its tasks: what it leaves is integration error
_LAMBDA_START = 1e-6  # λ when the first overshoot meets λ₀ = 0 (units of W·J², as the damping)
_FOLLOWED = 0.1    # a start within this fraction of the step (max |v|·dt) from where it led: the same problem


class GainRatioDamping:
    """λ for each step from how well the previous step's linear model predicted the merit.

    Args:
        floor: λ₀ ≥ 0, the configured damping (λ never goes below it).
        target_tasks: the tasks that have a target (a new target object is a new target).
    """

    def __init__(self, floor: float, target_tasks=()):
        self.floor = float(floor)
        self._target_tasks = list(target_tasks)
        self.reset()

    def reset(self) -> None:
        """Back to λ₀, with no prediction pending."""
        self.value = self.floor
        self._nu = 2.0
        self._expected = None  # what the previous step predicted (see expect)
        self._held = False  # the last ratio was not read (a stationary point): at rest, λ stays

    def update(self, q: np.ndarray, r: np.ndarray, w: np.ndarray) -> float:
        """λ for the step at q, whose stacked residuals are r and row weights w; returns λ."""
        expected, self._expected = self._expected, None
        if expected is None:
            return self.value
        q_next, targets_then, m, r0, w0, J, v, dt = expected
        m_now = float(np.dot(w * r, r))
        if m_now < m and self.value <= self.floor:  # ρ > 0 at λ₀: nothing to change (the common case)
            return self.value
        if self._held and abs(m_now - m) <= _HOLD * m:  # still at rest where it was held: λ stays
            return self.value
        self._held = False
        if not all(a is b for a, b in zip(targets_then, [t.target for t in self._target_tasks])):
            self.reset()  # a new target: a new problem
            return self.value
        if np.abs(q - q_next).max(initial=0.0) > _FOLLOWED * dt * np.abs(v).max(initial=0.0):
            return self.value  # not where the step led: its prediction says nothing here
        p = r0 + dt * np.dot(J, v)
        m_hat = float(np.dot(w0 * p, p))
        predicted = m - m_hat
        if not (predicted > _HOLD * m + _ROUNDOFF and m_hat > _MET * m):  # (also NaN)
            self._held = True
            return self.value
        rho = (m - m_now) / predicted
        if rho > 0.0:
            self.value = max(self.floor, self.value * max(1.0 / 3.0, 1.0 - (2.0 * rho - 1.0) ** 3))
            self._nu = 2.0
        else:
            self.value = max(self.value, self.floor, _LAMBDA_START) * self._nu
            self._nu *= 2.0
        return self.value

    def expect(self, q_next: np.ndarray, r: np.ndarray, w: np.ndarray, J: np.ndarray, v: np.ndarray, dt: float) -> None:
        """Record the step just taken (residuals r, weights w, Jacobian J at its start): v over dt to
        q_next. m̂ is computed at the next update, only if needed."""
        targets = tuple([t.target for t in self._target_tasks])
        self._expected = (q_next.copy(), targets, float(np.dot(w * r, r)), r, w, J, v, dt)
