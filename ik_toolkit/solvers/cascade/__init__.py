"""The strict cascade: task priorities as a cascade of least-squares levels under hard constraints.

Levels are the tasks' priorities (0 is the highest); a priority's inequality tasks are bounds,
a level of their own before its equality tasks (so a range holds whenever the levels above and
the hard constraints allow, and ``hierarchy="weighted"`` is one level of bounds, then the weighted
QP). The contacts (hard equalities) are met first, as the same rows at priority 0 would be.
Level k solves, in v (size nv),

    minimise    ‖J_k v − ẋ*_k‖²_W  +  ‖s‖²_W          (equality tasks; slack s of its inequality rows)
    subject to  the hard constraints: bounds, G v ≤ h, A v = b (limits, contacts, support polygon),
                lo_k ≤ C_k v − s ≤ hi_k                (its inequality tasks),
                every level j < k kept at its optimum

(a cascade of QPs, Kanoun, Lamiraux & Wieber 2011). A level's optimum is unique in its
task space, so "kept at its optimum" is linear: the rows it achieved stay achieved,
``F_j v = F_j v*_j`` (its equality rows and its violated inequality rows), and its
inequality rows that hold keep holding, ``lo_j ≤ C_j v ≤ hi_j``. The achieved rows are
eliminated: ``v = v* + Z z`` with Z an orthonormal basis of their common null space (QR
factors, appended to level by level), so each level is a least-squares problem in the
r = dim z freedom left to it, with the hard rows as ``lo ≤ D z ≤ hi`` (D = Z's rows for
the bounds).

Each level is solved by the first of these that applies (``level_qp.py``):

1. the closed form: the least-norm least-squares step in that freedom (the recursive task
   priority of Siciliano & Slotine 1991), when it meets every hard row — without active
   inequalities the cascade is that closed form, exactly. Consecutive levels of equality
   tasks take theirs from one QR of their stacked rows (nested: the columns of Q for a level
   span its rows in what the levels before it leave);
2. the level's QP in z. On DAQP (native, in C) it is warm-started with the rows active at
   the previous step, and a level that had active rows then goes there directly; DAQP's
   proximal iterations handle the semi-definite Hessian and make its answer exact, and its
   multipliers tell which rows the level needs. On other backends a primal–dual active set
   (Hintermüller, Ito & Kunisch 2002) from the previous step's active rows comes first (hold
   them as equalities, take the least-squares step in what is left, check the KKT
   conditions); then the backend's QP, whose near-active rows the same KKT iterations make
   exact. Levels with inequality rows go to the backend with their slacks.

On DAQP, once the levels above a level were all met and it had active bounds, the next steps
solve it and them in one QP (``one_shot.py``): its least squares with their rows (and the
contacts') as equalities.
Where the levels above can be met within the bounds, meeting them is their optimum, so this is
the same level k, without the closed forms above it; where they cannot, DAQP finds the QP
infeasible and the cascade solves the step.

Rows that a level needs (active with a positive multiplier) hold at every optimum of it
and are fixed for the levels below, which keeps those small and away from degenerate
vertices (more active bounds than freedom, as when a level saturates the velocity limits).

Regularisation: the last level adds ``damping · vᵀ M v`` (M the joint metric, identity by
default), as the weighted QP does, so that one level *is* the weighted QP. The levels above
are exact.

After integration, Newton-chord iterations within the limits bring the contacts, else the
top level, back to their predicted position-level outcome (``projection.py``).

Metric: with M = diag(m), the cascade runs in ṽ = M^{1/2} v (Jacobian columns scaled by
m^{-1/2}), where least norm is least M-norm (Chiaverini et al., eq. 74).

The parts, one file each:

- ``numerics.py``: the tolerances;
- ``rows.py``: the hard rows, and the same rows seen from a level's freedom;
- ``least_squares.py``: a level's least squares and the nested closed forms;
- ``level_qp.py``: a level's QP and active-set iterations, with their warm starts;
- ``one_shot.py``: a level and the levels above it as one DAQP QP;
- ``projection.py``: the Gauss–Newton projection after integration;
- ``cascade.py``: ``TaskHierarchy``, which runs them for one step.
"""

from .cascade import TaskHierarchy

__all__ = ["TaskHierarchy"]
