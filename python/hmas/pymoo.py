"""hmas as a vectorised pymoo problem (pymoo is an optional dependency: `pip install pymoo`).

    from pymoo.algorithms.moo.nsga2 import NSGA2
    from pymoo.optimize import minimize
    import hmas, hmas.pymoo
    res = minimize(hmas.pymoo.Problem(hmas.Model()), NSGA2(pop_size=100), ("n_gen", 200), seed=1)

The variables are the 15 log10 weights (and the log10 of each tuned filter knob) in the
config's boxes, as in `hmas pareto`; the whole population is one `Model.evaluate` call.
"""

import numpy as np

try:
    from pymoo.core.problem import Problem as _PymooProblem
except ImportError as e:  # pragma: no cover - depends on the environment
    raise ImportError("hmas.pymoo needs pymoo: pip install pymoo") from e

#: What a failed evaluation (status != "ok") is given, finite so that every operator works.
FAILED = 1.0e9


def weights_of(X):
    """The weights of log10 variables X: 10 ** X."""
    return np.power(10.0, np.asarray(X, dtype=np.float64))


class Problem(_PymooProblem):
    """A vectorised pymoo `Problem` over `model`'s weights.

    objectives: None for `[pareto] objectives` of the model's config (the mean ratio to passive
    of each group, or `force` in kN), or a list of groups of index names (`model.index_names`,
    `model.comfort_names`) or "force", as in `[pareto]`.

    constraints: "violation" (one column G = the violation of the caps and limits, Eq. 35, the
    constraint `hmas pareto` uses: G <= 0 exactly when the design is feasible), or "caps" (one
    column per capped index, ratio / c - 1 <= 0 for each finite cap of `[fitness] c` and of the
    ISO 2631-1 indices, then the violation, so that actuator and margin limits still count).

    threads: the evaluation threads (None: one per core). Each generation's outcomes are kept
    in `self.last` (the dict `Model.evaluate` returns).
    """

    def __init__(self, model, objectives=None, constraints="violation", threads=None, **kwargs):
        self.model = model
        self.threads = threads
        self.groups = None if objectives is None else [list(g) if not isinstance(g, str) else [g] for g in objectives]
        if self.groups is not None:
            names = list(model.index_names) + list(model.comfort_names)
            for k, g in enumerate(self.groups):
                for n in g:
                    if n != "force" and n not in names:
                        raise ValueError(
                            f"objectives[{k}]: unknown index `{n}` (the indices are "
                            f"{' '.join(names)}, and `force`)"
                        )
                if "force" in g and len(g) != 1:
                    raise ValueError(f"objectives[{k}]: `force` (kN) needs a group of its own")
            self._index = {n: j for j, n in enumerate(names)}
        n_obj = len(model.objective_names) if self.groups is None else len(self.groups)
        if constraints == "violation":
            self._caps = None
            n_constr = 1
        elif constraints == "caps":
            caps = np.concatenate([model.caps, model.comfort_caps])
            self._caps = [(j, c) for j, c in enumerate(caps) if np.isfinite(c)]
            n_constr = len(self._caps) + 1
        else:
            raise ValueError(f'constraints must be "violation" or "caps", not {constraints!r}')
        lo, hi = np.log10(model.w_min), np.log10(model.w_max)
        n_var = model.n_weights
        if len(model.knob_names):
            raise ValueError(
                "hmas.pymoo.Problem covers the 15 weights; a config that tunes filter knobs "
                f"({', '.join(model.knob_names)}) needs their boxes: evaluate them with "
                "Model.evaluate(W) on (n, 15 + knobs) arrays"
            )
        super().__init__(n_var=n_var, n_obj=n_obj, n_ieq_constr=n_constr, xl=lo, xu=hi, **kwargs)
        self.last = None

    def objectives_of(self, out):
        """The objectives (n, n_obj) of `Model.evaluate`'s outcomes."""
        if self.groups is None:
            return out["objectives"]
        ratios = np.hstack([out["ratios"], out["comfort_ratios"]])
        cols = []
        for g in self.groups:
            if g == ["force"]:
                cols.append(out["force_rms"].mean(axis=1) / 1e3)
            else:
                s = np.zeros(len(ratios))
                for n in g:
                    s = s + ratios[:, self._index[n]]
                cols.append(s / len(g))
        return np.column_stack(cols)

    def constraints_of(self, out):
        """G (n, n_ieq_constr) of `Model.evaluate`'s outcomes, G <= 0 when feasible."""
        v = np.where(out["feasible"], 0.0, out["violation"])
        if self._caps is None:
            return v[:, None]
        ratios = np.hstack([out["ratios"], out["comfort_ratios"]])
        cols = [ratios[:, j] / c - 1.0 for j, c in self._caps]
        return np.column_stack(cols + [v])

    def _evaluate(self, x, out, *args, **kwargs):
        o = self.model.evaluate(weights_of(x), threads=self.threads)
        self.last = o
        F = self.objectives_of(o)
        G = self.constraints_of(o)
        failed = o["status"] != "ok"
        F = np.where(failed[:, None] | ~np.isfinite(F), FAILED, F)
        G = np.where(failed[:, None] | ~np.isfinite(G), FAILED, G)
        out["F"] = F
        out["G"] = G
