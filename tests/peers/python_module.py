#!/usr/bin/env python3
"""The Python module (`hmas`, python/) against `hmas evaluate`, measured in one run, in turn.

1. Per-evaluation time, one thread, batches of 100 log-uniform weight sets: `Model.evaluate(W,
   threads=1)` timed around the call (array in, arrays out) against `hmas evaluate --threads
   1` on the same 100 sets, both by the executable's own timer (the evaluations alone, what it
   prints on stderr) and by the wall clock of the whole process (start, config, evaluator,
   JSON in and out).
2. One pymoo NSGA-II generation (population 100, two threads): `hmas.pymoo.Problem` against
   tests/peers/pymoo_nsga2.py's route (one `hmas evaluate` process per generation, JSON Lines
   over a pipe), the same seed, so both runs evaluate the same designs; the generation's wall
   time, and of it the time inside the problem's `_evaluate` (the rest is pymoo's own).

Rounds alternate the two routes, so that the machine's drift falls on both. Prints one JSON
document: the medians, and each ratio's median and quartiles over the rounds (a round's
ratio is of its two measurements, taken one after the other).

Usage: python3 tests/peers/python_module.py [--hmas target/release/hmas] [--eval-rounds 41]
       [--rounds 5] [--generations 10] [--pin CPU]
Needs: pip install ./python pymoo
"""
import argparse
import importlib.util
import json
import os
import pathlib
import re
import subprocess
import tempfile
import time

import numpy as np

import hmas
import hmas.pymoo

HERE = pathlib.Path(__file__).resolve().parent


def peer_problem():
    spec = importlib.util.spec_from_file_location("pymoo_nsga2", HERE / "pymoo_nsga2.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod.HmasProblem


def cli_once(exe, path, threads):
    t0 = time.perf_counter()
    p = subprocess.run(
        [exe, "evaluate", "--input", path, "--threads", str(threads)],
        capture_output=True,
        check=True,
    )
    wall = time.perf_counter() - t0
    secs = float(re.search(r"in ([0-9.]+) s", p.stderr.decode()).group(1))
    return secs, wall


def nsga2_seconds_per_generation(problem, generations, seed):
    """Wall seconds per generation, and of them the seconds inside the problem's _evaluate."""
    from pymoo.algorithms.moo.nsga2 import NSGA2
    from pymoo.optimize import minimize

    inner = problem._evaluate
    spent = [0.0]

    def timed(*args, **kwargs):
        t = time.perf_counter()
        inner(*args, **kwargs)
        spent[0] += time.perf_counter() - t

    problem._evaluate = timed
    t0 = time.perf_counter()
    minimize(problem, NSGA2(pop_size=100), ("n_gen", generations), seed=seed, verbose=False)
    return (time.perf_counter() - t0) / generations, spent[0] / generations


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--hmas", default="target/release/hmas")
    ap.add_argument("--rounds", type=int, default=5, help="NSGA-II rounds")
    ap.add_argument("--eval-rounds", type=int, default=41, help="per-evaluation rounds")
    ap.add_argument("--generations", type=int, default=10)
    ap.add_argument(
        "--pin", type=int, default=None, help="run the per-evaluation rounds on this CPU only"
    )
    a = ap.parse_args()
    cpus = os.sched_getaffinity(0)
    m = hmas.Model()
    rng = np.random.default_rng(28)
    lo, hi = np.log10(m.w_min), np.log10(m.w_max)
    W = 10.0 ** rng.uniform(lo, hi, (100, 15))
    py, cli, cli_wall = [], [], []
    with tempfile.TemporaryDirectory() as work:
        path = os.path.join(work, "w.jsonl")
        with open(path, "w") as fh:
            for w in W:
                fh.write(json.dumps({"q": list(w[:11]), "r": list(w[11:])}) + "\n")
        if a.pin is not None:
            os.sched_setaffinity(0, {a.pin})  # the hmas processes inherit it
        m.evaluate(W[:4], threads=1)  # warm-up: page in the module
        for _ in range(a.eval_rounds):
            t0 = time.perf_counter()
            m.evaluate(W, threads=1)
            py.append((time.perf_counter() - t0) / len(W))
            secs, wall = cli_once(a.hmas, path, 1)
            cli.append(secs / len(W))
            cli_wall.append(wall / len(W))
    os.sched_setaffinity(0, cpus)
    HmasProblem = peer_problem()
    gen_module, gen_cli, ev_module, ev_cli = [], [], [], []
    for r in range(a.rounds):
        g, e = nsga2_seconds_per_generation(hmas.pymoo.Problem(m, threads=2), a.generations, r + 1)
        gen_module.append(g)
        ev_module.append(e)
        g, e = nsga2_seconds_per_generation(HmasProblem(a.hmas), a.generations, r + 1)
        gen_cli.append(g)
        ev_cli.append(e)
    med = lambda v: float(np.median(v))  # noqa: E731

    def paired(a, b):
        """The ratio a/b round by round: its median and quartiles."""
        r = np.asarray(a) / np.asarray(b)
        return {"median": med(r), "q1": float(np.quantile(r, 0.25)), "q3": float(np.quantile(r, 0.75))}

    out = {
        "eval_rounds": a.eval_rounds,
        "pinned_to_cpu": a.pin,
        "nsga2_rounds": a.rounds,
        "per_evaluation_ms": {
            "python_threads_1": med(py) * 1e3,
            "hmas_evaluate_threads_1_own_timer": med(cli) * 1e3,
            "hmas_evaluate_threads_1_wall": med(cli_wall) * 1e3,
        },
        "python_over_hmas_evaluate_own_timer": paired(py, cli),
        "python_over_hmas_evaluate_wall": paired(py, cli_wall),
        "nsga2_generation_s": {
            "module": med(gen_module),
            "hmas_evaluate_pipe": med(gen_cli),
            "module_in_evaluate": med(ev_module),
            "hmas_evaluate_pipe_in_evaluate": med(ev_cli),
            "generations_per_round": a.generations,
        },
        "pipe_over_module_per_generation": paired(gen_cli, gen_module),
        "pipe_over_module_evaluation_per_generation": paired(ev_cli, ev_module),
        "raw": {
            "python": py,
            "cli": cli,
            "cli_wall": cli_wall,
            "gen_module": gen_module,
            "gen_cli": gen_cli,
            "evaluate_module": ev_module,
            "evaluate_cli": ev_cli,
        },
    }
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
