#!/usr/bin/env python3
"""The robust GA against CMA-ES (pycma) on the same problem and budget.

The problem is hmas's: minimise the penalised fitness of `hmas evaluate --config CONFIG` (by
default examples/robust.toml: eight conditions, H the mean of the conditions' H_c, every cap in
every condition) over the 15 log10 weights in [log10 w_min, log10 w_max] = [0, 15]. CMA-ES starts
from the Bryson design (its log10 weights, clipped into the box) with sigma0 = 2 decades,
population 4 + 3 ln 15 = 12 (pycma's default), bounds handled by pycma, and the same budget as the
GA (20 000 evaluations). Every generation goes through `hmas evaluate` (one process each), so both
searches see the same evaluator.

Reported per seed: the best feasible H CMA-ES reached (and after how many evaluations), the best
fitness if none was feasible, and hmas's GA best H for the same seed (`hmas run`).

Usage: python3 tests/peers/pycma_robust.py [--seeds 1,2,3] [--config examples/robust.toml]
       [--hmas target/release/hmas] [--budget 20000] [--skip-ga]
Needs: pip install cma
"""
import argparse
import json
import math
import os
import subprocess
import tempfile

import cma
import numpy as np


def evaluate(hmas, config, xs):
    lines = "".join(
        json.dumps({"q": list(10.0 ** np.asarray(x[:11])), "r": list(10.0 ** np.asarray(x[11:]))}) + "\n"
        for x in xs
    )
    p = subprocess.run(
        [hmas, "evaluate", "--config", config, "--input", "-", "--threads", "2"],
        input=lines.encode(), capture_output=True, check=True)
    out = []
    for line in p.stdout.decode().splitlines():
        o = json.loads(line)
        out.append((o["fitness"], o["status"] == "ok" and o["feasible"], o["h"]))
    return out


def bryson(hmas, config):
    p = subprocess.run([hmas, "compare", "--config", config, "--scenario", "random", "--json"],
                       capture_output=True, check=True)
    w = json.loads(p.stdout)["bryson_weights"]
    return np.clip(np.log10(np.array(w["q"] + w["r"])), 0.0, 15.0)


def run_cma(hmas, config, seed, budget):
    x0 = bryson(hmas, config)
    es = cma.CMAEvolutionStrategy(list(x0), 2.0, {"bounds": [0.0, 15.0], "seed": seed,
                                                  "maxfevals": budget, "verbose": -9})
    best_h, best_at, best_fit, n = math.inf, None, math.inf, 0
    while not es.stop() and n < budget:
        xs = es.ask()
        xs = xs[: budget - n]
        res = evaluate(hmas, config, xs)
        n += len(xs)
        for fit, feasible, h in res:
            best_fit = min(best_fit, fit)
            if feasible and h < best_h:
                best_h, best_at = h, n
        if len(xs) < es.popsize:
            break
        es.tell(xs, [r[0] for r in res])
    return best_h, best_at, best_fit, n


def run_ga(hmas, config, seed):
    with tempfile.TemporaryDirectory() as d:
        out = os.path.join(d, "run")
        subprocess.run([hmas, "run", "--config", config, "--seed", str(seed), "--out", out],
                       capture_output=True, check=True)
        b = json.load(open(os.path.join(out, "best.json")))
        return b["h"], b["feasible"], b["evaluations"]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", default="1,2,3")
    ap.add_argument("--config", default="examples/robust.toml")
    ap.add_argument("--hmas", default="target/release/hmas")
    ap.add_argument("--budget", type=int, default=20000)
    ap.add_argument("--skip-ga", action="store_true")
    a = ap.parse_args()
    print(f"pycma {cma.__version__}, config {a.config}, budget {a.budget}")
    for s in [int(x) for x in a.seeds.split(",")]:
        h, at, fit, n = run_cma(a.hmas, a.config, s, a.budget)
        line = f"seed {s}: CMA-ES best feasible H {h:.4f} (at evaluation {at}), best fitness {fit:.4f}, {n} evaluations"
        if not a.skip_ga:
            gh, gf, gn = run_ga(a.hmas, a.config, s)
            line += f"; hmas GA best H {gh:.4f} ({'feasible' if gf else 'infeasible'}, {gn} evaluations)"
        print(line, flush=True)


if __name__ == "__main__":
    main()
