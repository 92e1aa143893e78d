"""The compiled core's dense QP (src/core/dense_qp.cpp) against DAQP and ProxQP, from Python, on
the same QPs: random ones of the package's sizes, cold-started, and a control loop's sequence
(the same sizes, drifting data), warm-started.

    python3 run.py bench dense_qp [--repeats 7]

Each QP is solved by every solver in turn (interleaved), `repeats` times; the table gives the
median time per QP and its ratio to DAQP's, and the largest difference of the answers from
DAQP's (relative to max(1, |x|)) and how many answers differ by more than 1e-6 (ProxQP stops at its
residual tolerance, not at the exact optimum). Times include each solver's Python call.
"""

from __future__ import annotations

import argparse
import time

import daqp
import numpy as np

INF = np.inf


def random_qp(rng, n, m_eq, m_in, condition=1e3):
    """H positive definite (the given condition number), rows and bounds around a feasible point,
    some one-sided, c unrelated to it."""
    Q, _ = np.linalg.qr(rng.standard_normal((n, n)))
    H = (Q * np.geomspace(1.0, 1.0 / condition, n)) @ Q.T
    x0 = rng.uniform(-1, 1, n)
    A = rng.standard_normal((m_eq, n))
    G = rng.standard_normal((m_in, n))
    Gx = G @ x0
    gl, gu = Gx - rng.exponential(0.3, m_in), Gx + rng.exponential(0.3, m_in)
    gl[rng.random(m_in) < 0.3] = -INF
    lo, up = x0 - rng.exponential(0.5, n), x0 + rng.exponential(0.5, n)
    return [H, rng.standard_normal(n) * 10.0, A, A @ x0, G, gl, gu, lo, up]


def daqp_solver():
    def solve(H, c, A, b, G, gl, gu, lo, up):
        n = c.size
        M = np.vstack((G, A))
        sense = np.zeros(n + M.shape[0], dtype=np.int32)
        sense[n + G.shape[0]:] = 5
        x, _, exitflag, _ = daqp.solve(H, c, M, np.concatenate((up, gu, b)), np.concatenate((lo, gl, b)), sense,
                                       primal_tol=1e-9)
        return x if exitflag == 1 else None
    return solve


def core_solver(warm: bool):
    from ik_toolkit.solvers import compiled

    qp = compiled.core().DenseQP(1e-9)

    def solve(*data):
        if not warm:
            qp.reset()
        return qp.solve(*data)[0]
    return solve


def proxsuite_solver():
    import proxsuite

    def solve(H, c, A, b, G, gl, gu, lo, up):
        n = c.size
        big = 1e20
        solver = proxsuite.proxqp.dense.QP(n, A.shape[0], G.shape[0], True)
        solver.settings.eps_abs, solver.settings.eps_rel, solver.settings.verbose = 1e-9, 0.0, False
        solver.init(H, c, A, b, G, np.maximum(gl, -big), np.minimum(gu, big), np.maximum(lo, -big), np.minimum(up, big))
        solver.solve()
        return solver.results.x.copy()
    return solve


def gap(x, reference) -> float:
    """|x − reference|∞ / max(1, |reference|∞); 0 when neither solver found a solution."""
    if x is None or reference is None:
        return 0.0 if x is None and reference is None else np.inf
    return float(np.max(np.abs(x - reference)) / max(1.0, np.max(np.abs(reference))))


def run(cases, solvers, repeats):
    print(f"{'QPs':34s} {'solver':12s} {'median µs':>10s} {'× DAQP':>7s} {'max gap':>8s} {'gap > 1e-6':>10s}")
    for name, qps in cases:
        times = {s: [] for s in solvers}
        answers = {s: [] for s in solvers}
        for r in range(repeats):
            for s, solve in solvers.items():  # interleaved: the same load on every solver
                t0 = time.perf_counter()
                xs = [solve(*qp) for qp in qps]
                times[s].append((time.perf_counter() - t0) / len(qps))
                if r == 0:
                    answers[s] = xs
        reference = np.median(times["daqp"])
        for s in solvers:
            gaps = [gap(x, y) for x, y in zip(answers[s], answers["daqp"])]
            t = np.median(times[s])
            print(f"{name:34s} {s:12s} {t * 1e6:10.1f} {t / reference:7.2f} {max(gaps):8.1e} "
                  f"{sum(g > 1e-6 for g in gaps):4d} / {len(gaps)}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=7)
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    cases = []
    for n, m_eq, m_in in ((7, 0, 14), (20, 2, 40), (50, 5, 100), (100, 10, 200)):
        cases.append((f"random n={n} eq={m_eq} rows={m_in}", [random_qp(rng, n, m_eq, m_in) for _ in range(20)]))
    # a projection's shape (the strict cascade's on Talos): H = I, equalities and bounds only
    projections = []
    for _ in range(20):
        qp = random_qp(rng, 38, 15, 0, condition=1.0)
        qp[0] = np.eye(38)
        projections.append(qp)
    cases.append(("H = I, n=38 eq=15, bounds only", projections))
    # a control loop: one QP's data drifting, solved in sequence (the core warm-started)
    loop = [random_qp(rng, 40, 4, 80)]
    for _ in range(49):
        nxt = [a.copy() for a in loop[-1]]
        nxt[1] += 0.05 * rng.standard_normal(40)
        nxt[4] += 0.01 * rng.standard_normal(nxt[4].shape)
        loop.append(nxt)
    cold = {"daqp": daqp_solver(), "core (cold)": core_solver(False), "proxsuite": proxsuite_solver()}
    run(cases, cold, args.repeats)
    print()
    run([("loop n=40 eq=4 rows=80, 50 steps", loop)],
        {"daqp": daqp_solver(), "core (cold)": core_solver(False), "core (warm)": core_solver(True)}, args.repeats)


if __name__ == "__main__":
    main()
