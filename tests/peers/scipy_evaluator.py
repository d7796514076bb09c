#!/usr/bin/env python3
"""A SciPy evaluator of hmas's fitness: the peer of `hmas evaluate --threads 1` (issue #29).

What it is. The evaluation of one weight set as a competent NumPy/SciPy user writes it, for the
default configuration (the paper's car, class C road at 72 km/h, stationary RMS, the paper's
penalty): the same work `hmas evaluate` does for each line of its input, so that the two can be
timed against each other per evaluation.

- The model (A, B_u, B_w, C, D_u, D_w), the road spectrum (G_d, the left/right coherence, the
  rear delay), the output-weighting terms and the closed-form feedthrough tail are taken from
  model/tests/fixtures/gen_fixtures.py, the independent SciPy implementation of the model that
  the Rust crate's reference fixtures come from (imported: build_model, PARAMS, ROAD, Gd,
  coherence, Gd_tail_integral, lqr_terms). They are built once per process.
- Per weight set: Q_c = Cᵀ diag(q) C, R_c = D_uᵀ diag(q) D_u + diag(r), N_c = Cᵀ diag(q) D_u
  (docs/model.md §8); `scipy.linalg.solve_continuous_are(A, B_u, Q_c, R_c, s=N_c)`; the relative
  residual and its float64 rounding floor of docs/numerics.md §1, accepted when residual ≤
  max(1e-9, 100 × floor), as hmas accepts; closed-loop stability from the eigenvalues of
  A − B_u K. A solve that raises, is not finite, fails the residual test or does not stabilise is
  `care_failed` with fitness 1e6, as in hmas (`--rescale` retries a failed solve once on the
  equation divided by ‖R_c‖_F, which leaves K unchanged: gen_fixtures.py's fallback; off by
  default, so that the peer is plain SciPy).
- The stationary RMS of the 11 indices and the 4 actuator forces (docs/model.md §9), by a
  frequency quadrature vectorised over the nodes: the eigendecomposition A_cl = V Λ V⁻¹ once,
  then H(f) = C_cl V (j2πf − Λ)⁻¹ V⁻¹ b(f) + D(f) for all nodes in one (2 n_f × 22) @ (22 × 15)
  product, with the left and right tracks' input maps b_L = b₁ + b₃ e^{−j2πfτ},
  b_R = b₂ + b₄ e^{−j2πfτ} (the exact rear delay) and the PSD G_q (|H_L|² + |H_R|² +
  2γ Re H_L H_R*) (the exact coherence). When V is ill-conditioned (cond₁ V > 1e8) the nodes are
  solved directly instead: one batched `np.linalg.solve` over the (n_f, 22, 22) complex stack
  (`--method solve` always does that).
- The nodes: 8-point Gauss–Legendre panels in ln f between breakpoints: logarithmic ones
  (`--ppd` nodes per decade, 24 by default) from f_lo = min(0.01 Hz, a decade below the slowest
  pole) to 1000 Hz; above 10 Hz uniform ones every `--lin-periods` (2) periods 1/τ of the
  front/rear factor e^{−j2πfτ}, which a logarithmic grid does not resolve there; and
  f_d ± {1, 3, 8, 20, 50, …} σ around every lightly damped pole (σ = |Re λ|/2π ≤ 0.3 f_d, the
  geometric ones while below f_d/4), poles at the same place sharing one set. A rectangle
  below f_lo (the PSD is flat there) and the closed-form tail of the tyre load's −k_t q
  feedthrough beyond 1000 Hz (gen_fixtures' Gd_tail_integral). About 700 nodes per evaluation
  on box draws (hmas: 384, with Filon's rule on the oscillating panels instead). Against
  gen_fixtures.stationary_rms on about 65 000 nodes: within 8e-5 on the hardest designs
  measured (docs/performance.md).
- Ratios to the passive RMS (computed once, by the same quadrature), H = Σ w_j ratio_j,
  violation = Σ max(0, ratio_j / c_j − 1), fitness = H if feasible, else 13.2 + H +
  100 × violation, capped at 5e5 (docs/model.md §10: w = 1, c = 1.2).

hmas also computes the four ISO 2631-1 comfort indices in every evaluation (from the same pass
over its nodes, at no measurable cost: docs/performance.md); the peer does not, since the
default fitness does not need them.

Modes:
  python3 tests/peers/scipy_evaluator.py --input W.jsonl [--output F]
      evaluate each line {"q": [11], "r": [4]} (the file `hmas evaluate --input` reads); one
      JSON line per set out: status, feasible, fitness, h, violation, rms, ratios, force_rms,
      care_residual. `-` reads stdin. `--profile` prints where the time went on stderr.
  python3 tests/peers/scipy_evaluator.py --check [--sets 200] [--seed 29] [--tol 1e-3]
      draw log-uniform sets in hmas's box (w_min = 1, w_max = 1e15), evaluate them here and with
      `hmas evaluate --threads 1`, print the largest relative difference per quantity and its
      distribution over the sets (JSON); exit 1 unless every quantity (RMS, ratios, force RMS,
      H, fitness, violation) of every set hmas finds feasible is within --tol, at most
      --outlier-share (1 %) of the sets both solve have a quantity beyond --tol, every
      feasibility disagreement has a ratio within --tol of its cap, and at most 5 % of the sets
      fail in one evaluator only (SciPy's CARE fails on about 3 % of the box).
  python3 tests/peers/scipy_evaluator.py --bench [--n1 1000] [--n2 3000] [--rounds 5] [--pin CPU]
      differential timing, whole processes: t(N2 sets) − t(N1 sets) over N2 − N1 for
      `hmas evaluate --threads 1 --input F` and for `python3 scipy_evaluator.py --input F`, the
      rounds alternating the order; prints one JSON document with the per-evaluation times and
      the ratio SciPy/hmas per round (median, quartiles).

Options common to --check and --bench: --hmas BIN (default target/release/hmas).
Needs: numpy, scipy (the tests' venv target/pyenv has both). Runs on one thread: it sets
OPENBLAS_NUM_THREADS = OMP_NUM_THREADS = MKL_NUM_THREADS = 1 before NumPy is imported.
"""
import os

for _v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_v] = "1"

import argparse  # noqa: E402
import importlib.util  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import pathlib  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402

import numpy as np  # noqa: E402
import scipy.linalg as sla  # noqa: E402

HERE = pathlib.Path(__file__).resolve().parent
ROOT = HERE.parent.parent
OUTPUT_NAMES = ["zs_acc", "e1", "e2", "e3", "e4", "fd1", "fd2", "fd3", "fd4",
                "roll_acc", "pitch_acc"]
W_MIN, W_MAX = 1.0, 1.0e15          # hmas config: [ga] w_min, w_max
FIT_W = np.ones(11)                 # [fitness] w
FIT_C = np.full(11, 1.2)            # [fitness] c
FAILED_FITNESS = 1.0e6
F_MIN, F_MAX = 0.01, 1000.0         # Hz: the grid's nominal range, the tail beyond F_MAX
F_LIN = 10.0                        # Hz: uniform panels above, where the front/rear cross
                                    # terms oscillate faster than a logarithmic grid resolves
POLE_OFFSETS = np.concatenate([[1.0, 3.0, 8.0], 20.0 * 2.5 ** np.arange(30)])  # f_d ± k σ
EPS = np.finfo(float).eps


def load_reference():
    spec = importlib.util.spec_from_file_location(
        "gen_fixtures", ROOT / "model" / "tests" / "fixtures" / "gen_fixtures.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


class Evaluator:
    """The model, road and passive reference built once; `evaluate(q, r)` per weight set."""

    def __init__(self, ppd=24, method="eig", rescale=False, lin_periods=2.0):
        ref = load_reference()
        self.ref = ref
        p = dict(ref.PARAMS)
        self.p = p
        self.road = ref.ROAD
        self.A, self.Bu, Bw, self.C, self.Du, Dw = ref.build_model(p)
        self.Bq = Bw[:, :4]                                   # road heights q1..q4
        self.Dq = np.vstack([Dw[:, :4], np.zeros((4, 4))])   # 11 indices, then 4 forces
        self.v = self.road["v"]
        self.tau = (p["l_f"] + p["l_r"]) / self.v
        self.tail = np.diag(self.Dq @ self.Dq.T) * ref.Gd_tail_integral(F_MAX, self.road)
        self.ppd, self.method, self.rescale = ppd, method, rescale
        self.gl_n = 8
        self.gl_x, self.gl_w = np.polynomial.legendre.leggauss(self.gl_n)
        self.lin_periods = lin_periods
        # above F_LIN the front/rear cross terms oscillate with period 1/τ in f: breakpoints
        # every lin_periods / τ
        nl = int(math.ceil((F_MAX - F_LIN) * self.tau / lin_periods)) + 1
        self.lin_breaks = np.log(np.linspace(F_LIN, F_MAX, nl))
        self.stats = {"care": 0.0, "quadrature": 0.0, "n": 0, "nodes": 0, "solve_fallback": 0,
                      "rescaled": 0, "care_failed": 0}
        rms, frms = self.rms(np.zeros((4, 22)))
        if rms is None:
            raise RuntimeError("the passive car has no stationary RMS")
        self.passive = rms
        self.passive_force = frms
        self.stats["nodes"] = 0

    # ---- the frequency grid ------------------------------------------------------------------
    def grid(self, lam):
        """Quadrature nodes f and weights w (∫ g df ≈ Σ w g(f)) for the closed loop with
        eigenvalues lam, and f_lo: Gauss–Legendre panels in ln f between breakpoints on a
        logarithmic grid and around every lightly damped pole."""
        slow = np.min(np.abs(lam)) / (2 * math.pi)
        f_lo = min(F_MIN, 0.1 * slow)
        l_lo, l_hi = math.log(f_lo), math.log(F_MAX)
        nb = int(math.ceil((l_hi - l_lo) / math.log(10) * self.ppd / self.gl_n)) + 1
        parts = [np.linspace(l_lo, l_hi, nb)]
        parts.append(self.lin_breaks)
        # breakpoints f_d ± {1, 3, 8, 20, 50, …} σ around every lightly damped pole
        # (σ ≤ 0.3 f_d), the geometric ones while below f_d / 4; poles at the same place share
        # one set
        up = lam[lam.imag > 0]
        fd = up.imag / (2 * math.pi)
        sg = -up.real / (2 * math.pi)
        keep = sg <= 0.3 * fd
        last_f, last_s = -1.0, 0.0
        for i in np.argsort(fd[keep]):
            f0, s0 = fd[keep][i], max(sg[keep][i], 1e-9 * fd[keep][i])
            if last_s > 0 and abs(f0 - last_f) < 0.5 * min(s0, last_s) and 0.5 < s0 / last_s < 2:
                continue
            last_f, last_s = f0, s0
            k = POLE_OFFSETS[(POLE_OFFSETS <= 8.0) | (POLE_OFFSETS * s0 < 0.25 * f0)]
            pts = np.concatenate([f0 - s0 * k[::-1], [f0], f0 + s0 * k])
            parts.append(np.log(pts[pts > 0]))
        x = np.concatenate(parts)
        x = np.unique(np.clip(x, l_lo, l_hi))
        x = x[np.concatenate(([True], np.diff(x) > 1e-12))]
        mid = 0.5 * (x[1:] + x[:-1])
        half = 0.5 * np.diff(x)
        lf = (mid[:, None] + half[:, None] * self.gl_x[None, :]).ravel()
        f = np.exp(lf)
        w = (half[:, None] * self.gl_w[None, :]).ravel() * f     # d ln f = df / f
        return f, w, f_lo

    # ---- the stationary RMS ------------------------------------------------------------------
    def rms(self, K):
        """RMS of the 11 indices and the 4 forces under u = −K x, or (None, None) if unstable."""
        Acl = self.A - self.Bu @ K
        Ccl = np.vstack([self.C - self.Du @ K, -K])           # 15 × 22
        lam, V = np.linalg.eig(Acl)
        if not np.all(np.isfinite(lam)) or np.max(lam.real) >= 0.0:
            return None, None
        f, wq, f_lo = self.grid(lam)
        self.stats["nodes"] += f.size
        ph = np.exp(-2j * math.pi * self.tau * f)             # rear delay e^{−j2πfτ}
        s = 2j * math.pi * f
        n = Acl.shape[0]
        Vi = np.linalg.inv(V) if self.method == "eig" else None
        if Vi is not None and np.linalg.norm(V, 1) * np.linalg.norm(Vi, 1) < 1e8:
            CV = Ccl @ V                                        # 15 × 22
            VB = Vi @ self.Bq                                   # 22 × 4, modal coordinates
            R = np.reciprocal(s[:, None] - lam[None, :])        # n_f × 22
            # the left and right tracks' input maps b₁ + b₃ e^{−j2πfτ}, b₂ + b₄ e^{−j2πfτ}
            B2 = VB[None, :, 0:2] + ph[:, None, None] * VB[None, :, 2:4]     # n_f × 22 × 2
            T = (R[:, :, None] * B2).transpose(0, 2, 1).reshape(-1, n)         # 2 n_f × 22
            H = (T @ CV.T).reshape(-1, 2, 15)
            HL, HR = H[:, 0], H[:, 1]
        else:
            self.stats["solve_fallback"] += 1
            M = s[:, None, None] * np.eye(n)[None] - Acl[None]
            X = np.linalg.solve(M, np.broadcast_to(self.Bq, (f.size, n, 4)))   # n_f × 22 × 4
            H = Ccl @ X                                                          # n_f × 15 × 4
            HL = H[:, :, 0] + ph[:, None] * H[:, :, 2]
            HR = H[:, :, 1] + ph[:, None] * H[:, :, 3]
        HL = HL + (self.Dq[:, 0] + ph[:, None] * self.Dq[:, 2])
        HR = HR + (self.Dq[:, 1] + ph[:, None] * self.Dq[:, 3])
        n_sp = f / self.v
        G = self.ref.Gd(n_sp, self.road) / self.v
        gam = self.ref.coherence(n_sp, self.p["d"], self.road)
        psd = G[:, None] * (HL.real ** 2 + HL.imag ** 2 + HR.real ** 2 + HR.imag ** 2
                            + 2.0 * gam[:, None] * (HL.real * HR.real + HL.imag * HR.imag))
        # Gauss–Legendre in ln f, a flat head below f_lo, the feedthrough tail above F_MAX
        var = wq @ psd + psd[0] * f_lo + self.tail
        if not np.all(np.isfinite(var)):
            return None, None
        r = np.sqrt(np.maximum(var, 0.0))
        return r[:11], r[11:]

    # ---- the CARE ----------------------------------------------------------------------------
    def care(self, Qc, Rc, Nc):
        """X and K and the relative residual, or (None, None, residual) if not accepted."""
        A, B = self.A, self.Bu
        try:
            X = sla.solve_continuous_are(A, B, Qc, Rc, s=Nc)
        except (np.linalg.LinAlgError, ValueError):
            return None, None, math.inf
        if not np.all(np.isfinite(X)):
            return None, None, math.inf
        X = 0.5 * (X + X.T)
        XBN = X @ B + Nc
        K = np.linalg.solve(Rc, XBN.T)
        AtX = A.T @ X
        G = XBN @ K
        den = np.linalg.norm(Qc) + 2.0 * np.linalg.norm(AtX) + np.linalg.norm(G)
        res = np.linalg.norm(AtX + AtX.T - G + Qc) / den
        floor = EPS * np.linalg.norm(2.0 * np.abs(A.T) @ np.abs(X)
                                     + 2.0 * (np.abs(X) @ np.abs(B)) @ np.abs(K)
                                     + np.abs(Nc) @ np.abs(K) + np.abs(Qc)) / den
        if not (res <= max(1e-9, 100.0 * floor)) or not np.all(np.isfinite(K)):
            return None, None, float(res)
        return X, K, float(res)

    def evaluate(self, q, r):
        q, r = np.asarray(q, dtype=float), np.asarray(r, dtype=float)
        self.stats["n"] += 1
        if q.shape != (11,) or r.shape != (4,) or not (np.all(np.isfinite(q)) and np.all(
                np.isfinite(r)) and np.all(q > 0) and np.all(r > 0)):
            return failed("care_failed", None)
        t0 = time.perf_counter()
        Qc, Rc, Nc = self.ref.lqr_terms(self.C, self.Du, q, r)
        X, K, res = self.care(Qc, Rc, Nc)
        if K is None and self.rescale:
            c = np.linalg.norm(Rc)
            X, K, res = self.care(Qc / c, Rc / c, Nc / c)
            self.stats["rescaled"] += 1
        t1 = time.perf_counter()
        self.stats["care"] += t1 - t0
        if K is None:
            self.stats["care_failed"] += 1
            return failed("care_failed", res)
        rms, frms = self.rms(K)
        self.stats["quadrature"] += time.perf_counter() - t1
        if rms is None:
            self.stats["care_failed"] += 1
            return failed("care_failed", res)  # unstable closed loop, as hmas reports it
        ratios = rms / self.passive
        h = float(FIT_W @ ratios)
        violation = float(np.sum(np.maximum(ratios / FIT_C - 1.0, 0.0)))
        feasible = violation == 0.0
        fitness = h if feasible else float(FIT_W @ FIT_C) + h + 100.0 * violation
        return {"status": "ok", "feasible": feasible,
                "fitness": min(fitness, 0.5 * FAILED_FITNESS), "h": h, "violation": violation,
                "rms": dict(zip(OUTPUT_NAMES, rms.tolist())),
                "ratios": dict(zip(OUTPUT_NAMES, ratios.tolist())),
                "force_rms": frms.tolist(), "care_residual": res}


def failed(status, res):
    return {"status": status, "feasible": False, "fitness": FAILED_FITNESS, "h": None,
            "violation": None, "rms": None, "ratios": None, "force_rms": None,
            "care_residual": res}


def read_sets(path):
    fh = sys.stdin if path == "-" else open(path)
    sets = []
    for line in fh:
        if line.strip():
            o = json.loads(line)
            sets.append((o["q"], o["r"]))
    return sets


def write_sets(path, W):
    with open(path, "w") as fh:
        for w in W:
            fh.write(json.dumps({"q": w[:11].tolist(), "r": w[11:].tolist()}) + "\n")


def draw(n, seed):
    """n log-uniform weight sets in hmas's box, as rows of 15 (q1..q11, r1..r4)."""
    rng = np.random.default_rng(seed)
    return 10.0 ** rng.uniform(math.log10(W_MIN), math.log10(W_MAX), (n, 15))


def main_evaluate(a):
    warnings.simplefilter("ignore")  # SciPy's balancing warns on overflow; outcomes are checked
    t0 = time.perf_counter()
    ev = Evaluator(a.ppd, a.method, a.rescale, a.lin_periods)
    t1 = time.perf_counter()
    sets = read_sets(a.input)
    out = sys.stdout if a.output in (None, "-") else open(a.output, "w")
    t2 = time.perf_counter()
    for q, r in sets:
        out.write(json.dumps(ev.evaluate(q, r)) + "\n")
    t3 = time.perf_counter()
    out.flush()
    if a.profile:
        s = ev.stats
        n = max(s["n"], 1)
        ev_t = t3 - t2
        print(json.dumps({
            "sets": s["n"], "setup_s": t1 - t0, "evaluations_s": ev_t,
            "per_evaluation_ms": 1e3 * ev_t / n,
            "care_ms": 1e3 * s["care"] / n, "quadrature_ms": 1e3 * s["quadrature"] / n,
            "rest_ms": 1e3 * (ev_t - s["care"] - s["quadrature"]) / n,
            "care_share": s["care"] / ev_t, "quadrature_share": s["quadrature"] / ev_t,
            "mean_nodes": s["nodes"] / n, "solve_fallbacks": s["solve_fallback"],
            "rescaled": s["rescaled"], "care_failed": s["care_failed"]}, indent=1),
            file=sys.stderr)


# ---- --check: the same work as hmas evaluate? --------------------------------------------------
def hmas_evaluate(exe, path, threads=1):
    p = subprocess.run([exe, "evaluate", "--threads", str(threads), "--input", path],
                       capture_output=True, check=True)
    return [json.loads(line) for line in p.stdout.decode().splitlines() if line.strip()]


def as_vectors(o):
    """(rms 11, ratios 11, force_rms 4) of an outcome, from either evaluator."""
    return (np.array([o["rms"][n] for n in OUTPUT_NAMES]),
            np.array([o["ratios"][n] for n in OUTPUT_NAMES]),
            np.array(o["force_rms"], dtype=float))


def compare(mine, theirs, tol, outlier_share=0.01):
    """Largest relative difference per quantity over the sets both evaluators solved, the
    status and feasibility disagreements, and the verdict: within tol when every quantity of
    every set hmas finds feasible is within tol, at most outlier_share of the sets both solved
    have a quantity beyond tol, no feasibility disagreement is unexplained (a ratio within tol
    of its cap may fall on either side) and at most 5 % of the sets fail in one evaluator only."""
    keys = ("rms", "ratios", "force_rms", "h", "fitness", "violation")
    worst = {k: 0.0 for k in keys}
    where = {k: None for k in keys}
    worst_feasible = 0.0
    status = {"both_ok": 0, "both_failed": 0, "scipy_failed_hmas_ok": [],
              "hmas_failed_scipy_ok": []}
    feas_mismatch, feas_explained = [], []
    per_index = np.zeros(11)
    per_set, above = [], []
    n_feasible = 0
    for i, (a, b) in enumerate(zip(mine, theirs)):
        ok_a, ok_b = a["status"] == "ok", b["status"] == "ok"
        if not ok_a or not ok_b:
            if ok_a == ok_b:
                status["both_failed"] += 1
            elif ok_b:
                status["scipy_failed_hmas_ok"].append(
                    {"set": i, "scipy_status": a["status"], "care_residual": a["care_residual"],
                     "hmas_feasible": b["feasible"], "hmas_fitness": b["fitness"]})
            else:
                status["hmas_failed_scipy_ok"].append({"set": i, "hmas_status": b["status"]})
            continue
        status["both_ok"] += 1
        va, vb = as_vectors(a), as_vectors(b)
        d = {}
        for name, x, y in zip(("rms", "ratios", "force_rms"), va, vb):
            e = np.abs(x / y - 1.0)
            if name == "rms":
                per_index = np.maximum(per_index, e)
            d[name] = float(e.max())
        d["h"] = abs(a["h"] / b["h"] - 1.0)
        # the violation relative to max(1, its value): near 0 its absolute difference
        d["violation"] = abs(a["violation"] - b["violation"]) / max(1.0, abs(b["violation"]))
        if a["feasible"] == b["feasible"]:
            d["fitness"] = abs(a["fitness"] / b["fitness"] - 1.0)
        else:
            near = bool(np.any(np.abs(vb[1] / FIT_C - 1.0) <= tol))
            (feas_explained if near else feas_mismatch).append(i)
        for k, v in d.items():
            if v > worst[k]:
                worst[k], where[k] = v, i
        m = max(d.values())
        per_set.append(m)
        if m > tol:
            above.append(i)
        if b["feasible"]:
            n_feasible += 1
            worst_feasible = max(worst_feasible, m)
    n = len(mine)
    per_set = np.array(per_set) if per_set else np.zeros(1)
    beyond = int(np.sum(per_set > tol))
    one_failed = len(status["scipy_failed_hmas_ok"]) + len(status["hmas_failed_scipy_ok"])
    ok = (worst_feasible <= tol and beyond <= outlier_share * max(status["both_ok"], 1)
          and not feas_mismatch and one_failed <= 0.05 * n)
    return {"sets": n, "tolerance": tol, "within_tolerance": ok,
            "hmas_feasible_sets_both_ok": n_feasible,
            "max_rel_diff_on_hmas_feasible_sets": worst_feasible,
            "max_rel_diff": worst, "at_set": where,
            "per_set_max_rel_diff": {
                "median": float(np.median(per_set)), "p90": float(np.quantile(per_set, 0.9)),
                "p99": float(np.quantile(per_set, 0.99)), "max": float(per_set.max()),
                "sets_above_1e-4": int(np.sum(per_set > 1e-4)),
                "sets_above_tol": beyond, "sets_above_tol_list": above},
            "max_rel_diff_rms_per_index": dict(zip(OUTPUT_NAMES, per_index.tolist())),
            "status": status,
            "feasibility_disagreements_within_tol_of_a_cap": feas_explained,
            "feasibility_disagreements_unexplained": feas_mismatch}


def main_check(a):
    warnings.simplefilter("ignore")
    W = draw(a.sets, a.seed)
    with tempfile.TemporaryDirectory() as work:
        path = os.path.join(work, "w.jsonl")
        write_sets(path, W)
        theirs = hmas_evaluate(a.hmas, path)
    ev = Evaluator(a.ppd, a.method, a.rescale, a.lin_periods)
    mine = [ev.evaluate(w[:11], w[11:]) for w in W]
    out = compare(mine, theirs, a.tol, a.outlier_share)
    out.update({"seed": a.seed, "box": [W_MIN, W_MAX], "grid": {
        "gl_nodes_per_decade": a.ppd, "periods_per_panel_above_10_hz": a.lin_periods,
        "mean_nodes": ev.stats["nodes"] / max(ev.stats["n"], 1)},
        "solve_fallbacks": ev.stats["solve_fallback"], "rescaled": ev.stats["rescaled"]})
    print(json.dumps(out, indent=1))
    return 0 if out["within_tolerance"] else 1


# ---- --bench: per-evaluation time against hmas evaluate --threads 1 ---------------------------
def timed(cmd, pin):
    pre = (lambda: os.sched_setaffinity(0, {pin})) if pin is not None else None
    t0 = time.perf_counter()
    p = subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, check=True,
                       preexec_fn=pre)
    return time.perf_counter() - t0, p.stderr.decode()


def quartiles(v):
    v = np.asarray(v, dtype=float)
    return {"median": float(np.median(v)), "q1": float(np.quantile(v, 0.25)),
            "q3": float(np.quantile(v, 0.75)), "min": float(v.min()), "max": float(v.max())}


def main_bench(a):
    W = draw(a.n2, a.seed)
    peer = [sys.executable, str(pathlib.Path(__file__).resolve()), "--profile",
            "--ppd", str(a.ppd), "--lin-periods", str(a.lin_periods), "--method", a.method,
            "--output", os.devnull] + (["--rescale"] if a.rescale else [])
    rounds = []
    with tempfile.TemporaryDirectory() as work:
        paths = {}
        for n in (a.n1, a.n2):
            paths[n] = os.path.join(work, "w%d.jsonl" % n)
            write_sets(paths[n], W[:n])
        runs = {
            "hmas": lambda n: [a.hmas, "evaluate", "--threads", "1", "--input", paths[n]],
            "scipy": lambda n: peer + ["--input", paths[n]],
        }
        timed(runs["hmas"](a.n1), a.pin)   # warm-up: the page cache, the binary
        timed(peer + ["--input", paths[a.n1]], a.pin)
        for r in range(a.rounds):
            order = [("hmas", a.n1), ("hmas", a.n2), ("scipy", a.n1), ("scipy", a.n2)]
            if r % 2:
                order = order[::-1]
            load = os.getloadavg()[0]
            t, err = {}, {}
            for who, n in order:
                t[who, n], err[who, n] = timed(runs[who](n), a.pin)
            per = {who: (t[who, a.n2] - t[who, a.n1]) / (a.n2 - a.n1) for who in runs}
            prof = json.loads(err["scipy", a.n2][err["scipy", a.n2].index("{"):])
            rounds.append({"load_1min": load, "wall_s": {"%s_%d" % k: v for k, v in t.items()},
                           "per_evaluation_ms": {k: 1e3 * v for k, v in per.items()},
                           "ratio_scipy_over_hmas": per["scipy"] / per["hmas"],
                           "scipy_profile_n2": prof})
            print("round %d: hmas %.3f ms, scipy %.3f ms, ratio %.2f (load %.2f)" % (
                r + 1, 1e3 * per["hmas"], 1e3 * per["scipy"], per["scipy"] / per["hmas"], load),
                file=sys.stderr)
    prof = [x["scipy_profile_n2"] for x in rounds]
    out = {
        "sets": [a.n1, a.n2], "seed": a.seed, "rounds": a.rounds, "pinned_to_cpu": a.pin,
        "hmas": a.hmas, "python": sys.version.split()[0], "numpy": np.__version__,
        "scipy": __import__("scipy").__version__,
        "per_evaluation_ms": {
            "hmas_evaluate_threads_1": quartiles([x["per_evaluation_ms"]["hmas"] for x in rounds]),
            "scipy": quartiles([x["per_evaluation_ms"]["scipy"] for x in rounds])},
        "ratio_scipy_over_hmas": quartiles([x["ratio_scipy_over_hmas"] for x in rounds]),
        "scipy_split_ms": {k: float(np.median([p[k] for p in prof]))
                           for k in ("per_evaluation_ms", "care_ms", "quadrature_ms", "rest_ms",
                                     "mean_nodes")},
        "scipy_care_failures_n2": [p["care_failed"] for p in prof][0],
        "load_1min": [x["load_1min"] for x in rounds],
        "raw": rounds,
    }
    print(json.dumps(out, indent=1))


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--input")
    ap.add_argument("--output")
    ap.add_argument("--profile", action="store_true")
    ap.add_argument("--check", action="store_true")
    ap.add_argument("--bench", action="store_true")
    ap.add_argument("--hmas", default=str(ROOT / "target" / "release" / "hmas"))
    ap.add_argument("--sets", type=int, default=200)
    ap.add_argument("--seed", type=int, default=29)
    ap.add_argument("--tol", type=float, default=1e-3)
    ap.add_argument("--outlier-share", type=float, default=0.01)
    ap.add_argument("--n1", type=int, default=1000)
    ap.add_argument("--n2", type=int, default=3000)
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--pin", type=int, default=None)
    ap.add_argument("--ppd", type=int, default=24)
    ap.add_argument("--lin-periods", type=float, default=2.0)
    ap.add_argument("--method", choices=("eig", "solve"), default="eig")
    ap.add_argument("--rescale", action="store_true")
    a = ap.parse_args()
    if a.check:
        sys.exit(main_check(a))
    if a.bench:
        return main_bench(a)
    if a.input is None:
        ap.error("one of --input, --check, --bench")
    main_evaluate(a)


if __name__ == "__main__":
    main()
