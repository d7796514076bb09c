"""pymoo's NSGA-II on hmas.pymoo.Problem, its final front checked with `hmas evaluate`."""

import numpy as np
import pytest

pytest.importorskip("pymoo", reason="pymoo is an optional dependency (.ci/run installs it)")

from pymoo.algorithms.moo.nsga2 import NSGA2  # noqa: E402
from pymoo.optimize import minimize  # noqa: E402

import hmas  # noqa: E402
import hmas.pymoo  # noqa: E402
from conftest import run_hmas_evaluate  # noqa: E402

GROUPS = [["zs_acc"], ["e1", "e2", "e3", "e4"], ["fd1", "fd2", "fd3", "fd4"]]


def objectives_from_cli(line):
    """The default [pareto] objectives of one `hmas evaluate` line: each group's mean ratio,
    summed in the group's order as hmas sums it."""
    f = []
    for g in GROUPS:
        s = 0.0
        for n in g:
            s += line["ratios"][n]
        f.append(s / len(g))
    return f


@pytest.mark.parametrize("constraints", ["violation", "caps"])
def test_nsga2_20_x_10_front_re_evaluates_to_the_same_objectives(model, tmp_path, constraints):
    prob = hmas.pymoo.Problem(model, constraints=constraints)
    assert prob.n_var == 15 and prob.n_obj == 3
    assert model.objective_names == ("comfort", "motor", "road_holding")
    res = minimize(prob, NSGA2(pop_size=20), ("n_gen", 10), seed=1, verbose=False)
    assert res.algorithm.evaluator.n_eval == 20 * 10
    X = np.atleast_2d(res.X)
    F = np.atleast_2d(res.F)
    assert len(X) >= 1
    lines = run_hmas_evaluate(hmas.pymoo.weights_of(X), tmp_path=tmp_path)
    cli = np.array([objectives_from_cli(o) for o in lines])
    # Bit for bit: the same weights give the same objectives through the executable.
    assert np.array_equal(cli.view(np.uint64), F.view(np.uint64)), (cli, F)
    # pymoo's feasibility is hmas's.
    G = np.atleast_2d(res.G)
    assert [bool(np.all(g <= 0.0)) for g in G] == [o["feasible"] for o in lines]
    # The search did something: each objective's best on the front beats passive (ratio 1).
    assert np.all(F.min(axis=0) < 1.0)
    if constraints == "caps":
        # One column per cap of [fitness] c (the ISO indices have none), then the violation.
        assert G.shape[1] == 11 + 1


def test_custom_objectives_and_errors(model):
    p = hmas.pymoo.Problem(model, objectives=[["zs_acc"], "force"])
    out = {}
    X = np.full((3, 15), 6.0)
    p._evaluate(X, out)
    o = model.evaluate(hmas.pymoo.weights_of(X))
    assert out["F"].shape == (3, 2)
    assert np.array_equal(out["F"][:, 0], o["ratios"][:, 0])
    assert np.allclose(out["F"][:, 1], o["force_rms"].mean(axis=1) / 1e3)
    with pytest.raises(ValueError, match="nope"):
        hmas.pymoo.Problem(model, objectives=[["nope"]])
    with pytest.raises(ValueError, match="constraints"):
        hmas.pymoo.Problem(model, constraints="both")
