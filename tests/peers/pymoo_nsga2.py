#!/usr/bin/env python3
"""hmas pareto against pymoo's NSGA-II on the same problem and budget.

The problem is hmas's: the 15 log10 weights in [log10 w_min, log10 w_max], the default
objectives (mean ratio to passive of [zs_acc], [e1..e4], [fd1..fd4]) and the caps as one
constraint (the violation sum_j max(0, ratio_j / c_j - 1) <= 0). pymoo evaluates through
`hmas evaluate` (one process per generation), so both searches see the same evaluator.
pymoo runs with its NSGA-II defaults for real variables (SBX eta 15 p 0.9, PM eta 20),
population 100, 200 generations, duplicates eliminated.

Reported per seed: the hypervolume (reference 1.2, 1.2, 1.2) of
  - pymoo's result (the non-dominated feasible designs of its last population),
  - pymoo's archive (the feasible non-dominated set of everything it evaluated),
  - hmas pareto's front.json (the same archive definition), with and without the Bryson seed;
and, as an independent check of hmas's exact hypervolume, pymoo's HV indicator applied to
hmas's front.

Usage: python3 tests/peers/pymoo_nsga2.py [--seeds 1,2,3] [--hmas target/release/hmas]
Needs: pip install pymoo
"""
import argparse
import json
import os
import subprocess
import sys
import tempfile

import numpy as np
from pymoo.algorithms.moo.nsga2 import NSGA2
from pymoo.core.problem import Problem
from pymoo.indicators.hv import HV
from pymoo.optimize import minimize
from pymoo.util.nds.non_dominated_sorting import NonDominatedSorting

GROUPS = [["zs_acc"], ["e1", "e2", "e3", "e4"], ["fd1", "fd2", "fd3", "fd4"]]
REF = np.array([1.2, 1.2, 1.2])
BUDGETS = (5000, 10000, 20000)


class HmasProblem(Problem):
    def __init__(self, hmas):
        super().__init__(n_var=15, n_obj=3, n_ieq_constr=1, xl=0.0, xu=15.0)
        self.hmas = hmas
        self.seen_f = []
        self.seen_g = []

    def _evaluate(self, x, out, *args, **kwargs):
        lines = "".join(
            json.dumps({"q": list(10.0 ** r[:11]), "r": list(10.0 ** r[11:])}) + "\n"
            for r in x
        )
        p = subprocess.run(
            [self.hmas, "evaluate", "--input", "-", "--threads", "2"],
            input=lines.encode(),
            capture_output=True,
            check=True,
        )
        f, g = [], []
        for line in p.stdout.decode().splitlines():
            o = json.loads(line)
            if o["status"] != "ok" or o["ratios"]["zs_acc"] is None:
                f.append([1e9] * 3)
                g.append([1e9])
                continue
            f.append([np.mean([o["ratios"][n] for n in grp]) for grp in GROUPS])
            g.append([o["violation"] if not o["feasible"] else 0.0])
        out["F"] = np.array(f)
        out["G"] = np.array(g)
        self.seen_f.extend(f)
        self.seen_g.extend(g)


def archive_hv(f, g):
    f, g = np.asarray(f), np.asarray(g).ravel()
    feas = f[g <= 0.0]
    if len(feas) == 0:
        return 0.0, 0
    front = feas[NonDominatedSorting().do(feas, only_non_dominated_front=True)]
    return float(HV(ref_point=REF)(front)), len(front)


def hmas_front(hmas, seed, bryson, workdir):
    out = os.path.join(workdir, f"hmas-{seed}-{int(bryson)}")
    cfg = os.path.join(workdir, f"cfg-{int(bryson)}.toml")
    with open(cfg, "w") as fh:
        fh.write(f"[pareto]\nseed_bryson = {'true' if bryson else 'false'}\n")
    subprocess.run(
        [hmas, "pareto", "--config", cfg, "--out", out, "--seed", str(seed), "--workers", "0"],
        check=True,
        capture_output=True,
    )
    with open(os.path.join(out, "front.json")) as fh:
        fr = json.load(fh)
    pts = np.array([d["objectives"] for d in fr["designs"]])
    # The hypervolume after the last generation within each budget (history.csv).
    at = {}
    with open(os.path.join(out, "history.csv")) as fh:
        rows = [r.split(",") for r in fh.read().splitlines()[1:]]
    for budget in BUDGETS:
        within = [float(r[1]) for r in rows if int(r[4]) <= budget]
        at[budget] = within[-1] if within else 0.0
    return fr["hypervolume"], float(HV(ref_point=REF)(pts)), len(pts), at


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", default="1,2,3")
    ap.add_argument("--hmas", default="target/release/hmas")
    a = ap.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as work:
        for seed in [int(s) for s in a.seeds.split(",")]:
            prob = HmasProblem(a.hmas)
            res = minimize(prob, NSGA2(pop_size=100), ("n_gen", 200), seed=seed, verbose=False)
            final = 0.0
            if res.F is not None:
                ok = np.atleast_2d(res.F)[np.atleast_1d(res.CV).ravel() <= 0.0]
                final = float(HV(ref_point=REF)(ok)) if len(ok) else 0.0
            arch, n_arch = archive_hv(prob.seen_f, prob.seen_g)
            arch_at = {
                b: archive_hv(prob.seen_f[:b], prob.seen_g[:b])[0] for b in BUDGETS
            }
            row = {
                "seed": seed,
                "pymoo_evaluations": len(prob.seen_f),
                "pymoo_result_hv": final,
                "pymoo_archive_hv": arch,
                "pymoo_archive_size": n_arch,
                "pymoo_archive_hv_at": arch_at,
            }
            for bryson in (False, True):
                hv, hv_pymoo, n, at = hmas_front(a.hmas, seed, bryson, work)
                key = "hmas_bryson" if bryson else "hmas"
                row[f"{key}_hv"] = hv
                row[f"{key}_hv_by_pymoo"] = hv_pymoo
                row[f"{key}_front_size"] = n
                row[f"{key}_hv_at"] = at
            rows.append(row)
            print(json.dumps(row), flush=True)
    json.dump(rows, sys.stdout, indent=1)
    print()


if __name__ == "__main__":
    main()
