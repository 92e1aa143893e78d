"""The step's guarantees under a seeded fuzz (benchmarks/fuzz.py has the long run and the classes).

Random stacks of every task type on the catalog robots (ur5, panda, talos) and URDFs of
example-robot-data (z1, kinova, solo12 with a free flyer), all three backends, both hierarchies,
dt from 1e-4 to 0.1 s, weights from 1e-12 to 1e6, far targets, starts past the limits. Every step:
finite q and v; within the joint limits; an ok/relaxed step within the velocity limits as
|q_next ⊖ q|/dt and with no real-time collision distance < 0 that was not there before; a
fallback step within the velocity limits (the base: its default bounds); infeasible /
solver_failed only when v = 0 does not meet the hard constraints."""

import collections
import importlib.util
from pathlib import Path

import pytest

_PATH = Path(__file__).parents[1] / "benchmarks" / "fuzz.py"
_SPEC = importlib.util.spec_from_file_location("ikt_benchmark_fuzz", _PATH)
fuzz = importlib.util.module_from_spec(_SPEC)
_SPEC.loader.exec_module(fuzz)

GUARANTEES = [c for c in fuzz.CLASSES if c != "slow"]  # (time is measured in benchmarks/, never asserted)


def test_seeded_fuzz_keeps_every_guarantee():
    covered = collections.Counter()
    counts, per, done, examples = fuzz.run(1200, seed=19, episode=12, covered=covered)
    assert done == 1200
    robots = {r for r, _, _ in covered}
    combos = {(b, h) for _, b, h in covered}
    assert robots == set(fuzz.ROBOTS) and combos == {(b, h) for b in fuzz.BACKENDS for h in fuzz.HIERARCHIES}
    broken = {c: counts[c] for c in GUARANTEES if counts[c]}
    assert not broken, f"{broken}; first cases: { {c: examples[c] for c in broken} }"


def test_seeded_fuzz_of_the_compiled_stacks_keeps_every_guarantee_on_both_paths(both_paths):
    """Only the stacks the compiled step takes (weighted, daqp / proxsuite, its tasks and bounds):
    every step on the path under test, and every guarantee kept."""
    paths = collections.Counter()
    counts, per, done, examples = fuzz.run(600, seed=5, episode=12, core_only=True, paths=paths)
    assert done == 600
    assert paths == {"compiled" if both_paths == "compiled" else "Python": 600}
    broken = {c: counts[c] for c in GUARANTEES if counts[c]}
    assert not broken, f"{broken}; first cases: { {c: examples[c] for c in broken} }"


# Cases the fuzz of the compiled stacks found on the compiled path before its safeguard (seed,
# episode, step, defect): an empty box (acceleration limits alone past a position limit) whose
# clipped fallback left the velocity box; the active set failing on an ill-conditioned H (now its
# proximal rescue), so solver_failed where v = 0 was admissible
FOUND_CORE = [(0, 1344, 7, "unbounded"), (0, 3183, 0, "false_status")]


@pytest.mark.parametrize("seed, episode, at, defect", FOUND_CORE)
def test_cases_the_fuzz_of_the_compiled_stacks_found(seed, episode, at, defect, both_paths):
    label, ik, q, dt, velocity, collision = fuzz.replay(seed, episode, core_only=True)
    assert (ik.compiled is not None) == (both_paths == "compiled")
    for i in range(at + 2):
        found, step = fuzz.check_step(ik, q, dt, velocity, collision)
        broken = [c for c in found if c in GUARANTEES]
        assert not broken, f"{label}, step {i}: {broken}"
        q = step.q


# Cases the fuzz found before the fixes (seed, episode, the step where the guarantee first broke):
# a false infeasible / solver_failed (v = 0 admissible: OSQP, ProxQP and DAQP level QPs), an unbounded
# fallback (the base), collision distances < 0 after the step (the last one after the contacts' projection).
FOUND = [(3, 34, 0, "false_status"), (3, 36, 0, "false_status"), (4, 12, 0, "false_status"), (2, 28, 0, "false_status"),
         (3, 92, 0, "false_status"), (4, 29, 0, "false_status"),
         (3, 60, 2, "unbounded"), (3, 75, 5, "unbounded"), (4, 104, 3, "unbounded"),
         (2, 35, 1, "unbounded"),
         (3, 61, 19, "collision"), (3, 62, 0, "collision"), (4, 57, 8, "collision"), (2, 29, 0, "collision")]


@pytest.mark.parametrize("seed, episode, at, defect", FOUND)
def test_cases_the_fuzz_found(seed, episode, at, defect):
    label, ik, q, dt, velocity, collision = fuzz.replay(seed, episode)
    for i in range(at + 2):
        found, step = fuzz.check_step(ik, q, dt, velocity, collision)
        broken = [c for c in found if c in GUARANTEES]
        assert not broken, f"{label}, step {i}: {broken}"
        q = step.q
