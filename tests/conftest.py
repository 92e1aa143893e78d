import numpy as np
import pytest

import ik_toolkit as ikt


@pytest.fixture(scope="session")
def ur5():
    return ikt.load_robot("ur5")


@pytest.fixture(scope="session")
def panda():
    return ikt.load_robot("panda")


@pytest.fixture(scope="session")
def talos():
    return ikt.load_robot("talos")


@pytest.fixture
def rng():
    return np.random.default_rng(1234)


def fd_jacobian(robot, task, q, h=1e-6):
    """Central finite differences of task.residual along the tangent space."""
    J = np.zeros((task.dim, robot.nv))
    for i in range(robot.nv):
        dq = np.zeros(robot.nv)
        dq[i] = h
        robot.update(robot.integrate(q, dq))
        rp = task.compute(robot).residual.copy()
        robot.update(robot.integrate(q, -dq))
        rm = task.compute(robot).residual.copy()
        J[:, i] = (rp - rm) / (2 * h)
    robot.update(q)
    return J


@pytest.fixture(params=["compiled", "python"])
def both_paths(request, monkeypatch):
    """Runs a test with the weighted step in the compiled core and on the pure-Python path
    (IKT_PURE_PYTHON=1, read when a DifferentialIK is built); the compiled run is skipped where
    the core is not built or IKT_PURE_PYTHON is set for the whole suite."""
    from ik_toolkit.solvers import compiled

    if request.param == "python":
        monkeypatch.setenv("IKT_PURE_PYTHON", "1")
    elif compiled.pure_python_forced() or compiled.core() is None:
        pytest.skip("the compiled core is not built, or IKT_PURE_PYTHON is set")
    return request.param
