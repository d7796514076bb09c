"""The module against `hmas evaluate` and `hmas gain`, bit for bit; its errors; the GIL."""

import json
import subprocess
import threading
import time

import numpy as np
import pytest

import hmas
from conftest import hmas_bin, log_uniform, run_hmas_evaluate


def as_float(v):
    return np.nan if v is None else float(v)


def same_bits(a, b):
    """Equal as float64 bits, NaN (JSON null) matching NaN."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    if a.shape != b.shape:
        return False
    na, nb = np.isnan(a), np.isnan(b)
    return np.array_equal(na, nb) and np.array_equal(a[~na].view(np.uint64), b[~nb].view(np.uint64))


def compare_with_cli(m, W, lines):
    out = m.evaluate(W, threads=2)
    names, comfort = m.index_names, m.comfort_names
    cli = {
        "h": [as_float(o["h"]) for o in lines],
        "fitness": [as_float(o["fitness"]) for o in lines],
        "violation": [as_float(o["violation"]) for o in lines],
        "rms": [[as_float(o["rms"][n]) for n in names] for o in lines],
        "ratios": [[as_float(o["ratios"][n]) for n in names] for o in lines],
        "force_rms": [[as_float(x) for x in o["force_rms"]] for o in lines],
        "force_peak": [[as_float(x) for x in o["force_peak"]] for o in lines],
        "comfort": [[as_float(o["comfort"][n]) for n in comfort] for o in lines],
        "comfort_ratios": [[as_float(o["comfort_ratios"][n]) for n in comfort] for o in lines],
    }
    assert len(lines) == len(W)
    for k, v in cli.items():
        assert same_bits(out[k], v), f"{k} differs from hmas evaluate"
    assert list(out["feasible"]) == [o["feasible"] for o in lines]
    assert list(out["status"]) == [o["status"] for o in lines]
    return out


def test_200_log_uniform_weight_sets_are_bit_for_bit_hmas_evaluate(model, tmp_path):
    W = log_uniform(model, 200, seed=28)
    out = compare_with_cli(model, W, run_hmas_evaluate(W, tmp_path=tmp_path))
    # The sample is not degenerate: evaluations succeed, some designs are feasible and some not.
    ok = out["status"] == "ok"
    assert ok.sum() > 150, out["status"]
    assert 0 < out["feasible"].sum() < ok.sum()
    assert np.all(np.isfinite(out["h"][ok]))


def test_a_partial_config_is_layered_like_the_cli(tmp_path):
    text = "[vehicle]\nm_s = 900.0\n[fitness]\nmin_disk_margin = 0.99\n"
    m = hmas.Model(text)
    assert "m_s = 900.0" in m.config
    W = log_uniform(m, 20, seed=3)
    out = compare_with_cli(m, W, run_hmas_evaluate(W, config_text=text, tmp_path=tmp_path))
    # The same file by path gives the same bits.
    cfg = tmp_path / "same.toml"
    cfg.write_text(text)
    again = hmas.Model(cfg).evaluate(W)
    assert same_bits(again["h"], out["h"]) and same_bits(again["margin"], out["margin"])
    # Below the required 0.99 the fitness's margin is the multiloop α that Model.margins
    # reports (above it, a bound that proves the requirement).
    below = np.flatnonzero((out["status"] == "ok") & (out["margin"] < 0.99))
    assert len(below) > 0
    for i in below[:3]:
        mg = m.margins(W[i, :11], W[i, 11:])
        assert mg["alpha"] == pytest.approx(out["margin"][i], rel=1e-6)
        assert mg["input"]["multiloop"]["alpha"] == mg["alpha"]
        assert len(mg["input"]["loops"]) == 4 and mg["law"] == "lqr"


def test_the_dict_form_and_the_array_form_agree(model):
    W = log_uniform(model, 7, seed=5)
    a = model.evaluate(W, threads=1)
    b = model.evaluate({"q": W[:, :11], "r": W[:, 11:]})
    for k in ("h", "fitness", "rms", "ratios", "force_rms", "comfort", "objectives"):
        assert same_bits(a[k], b[k]), k
    assert a["rms"].shape == (7, 11) and a["force_rms"].shape == (7, 4)
    assert a["objectives"].shape == (7, len(model.objective_names))


def test_gain_is_hmas_gain(model, tmp_path):
    W = log_uniform(model, 40, seed=11)
    out = model.evaluate(W)
    i = int(np.flatnonzero(out["status"] == "ok")[0])
    q, r = W[i, :11], W[i, 11:]
    g = model.gain(q, r)
    n = g["A"].shape[0]
    assert g["K"].shape == (4, n) and g["X"].shape == (n, n) and len(g["poles"]) == n
    assert np.all(g["poles"].real < 0)
    # K rebuilds the closed loop whose poles are reported.
    acl = g["A"] - g["B_u"] @ g["K"]
    assert np.sort_complex(np.linalg.eigvals(acl)) == pytest.approx(np.sort_complex(g["poles"]), rel=1e-6, abs=1e-6)
    wf = tmp_path / "w.json"
    wf.write_text(json.dumps({"q": [float(x) for x in q], "r": [float(x) for x in r]}))
    p = subprocess.run(
        [hmas_bin(), "gain", "--weights", str(wf), "--format", "json"], capture_output=True
    )
    assert p.returncode == 0, p.stderr.decode()
    doc = json.loads(p.stdout)
    assert same_bits(g["K"], doc["k"]), "K differs from hmas gain"
    assert same_bits(g["X"], doc["x"]), "X differs from hmas gain"
    assert same_bits(g["A"], doc["plant"]["a"]) and same_bits(g["B_u"], doc["plant"]["b_u"])
    poles = np.array([complex(re, im) for re, im in doc["closed_loop_poles"]])
    assert same_bits(g["poles"].real, poles.real) and same_bits(g["poles"].imag, poles.imag)
    assert list(g["state_names"]) == doc["states"]


def test_model_properties(model):
    assert model.index_names[0] == "zs_acc" and len(model.index_names) == 11
    assert model.passive_rms.shape == (11,) and np.all(model.passive_rms > 0)
    assert "[vehicle]" in model.config and "[ga]" in model.config and "[pareto]" in model.config
    # The printed config is complete and gives the same model.
    again = hmas.Model(model.config)
    assert same_bits(again.passive_rms, model.passive_rms)


@pytest.mark.parametrize(
    "config, words",
    [
        ("[vehicle]\nm_ss = 1.0\n", ["m_ss"]),
        ("[vehicle]\nm_s = -5.0\n", ["m_s"]),
        ("[ga]\nelites = 500\n", ["ga.elites"]),
        ("[pareto]\nobjectives = [[\"zs_acc\"], [\"nope\"]]\n", ["pareto.objectives[1]", "nope"]),
        ("[vehicle]\nm_s = 71000.0\n", ["m_s", "allow-implausible"]),
        ("[vehicle\n", ["config"]),
    ],
)
def test_a_bad_config_raises_value_error_naming_the_field(config, words):
    with pytest.raises(ValueError) as e:
        hmas.Model(config)
    for w in words:
        assert w in str(e.value), str(e.value)


def test_a_missing_config_file_is_named(tmp_path):
    p = tmp_path / "nope.toml"
    with pytest.raises(ValueError, match="nope.toml"):
        hmas.Model(p)
    with pytest.raises(ValueError, match="config must be"):
        hmas.Model(12)


def test_implausible_values_can_be_allowed():
    m = hmas.Model("[vehicle]\nm_s = 71000.0\n", allow_implausible=True)
    assert "m_s = 71000.0" in m.config


@pytest.mark.parametrize(
    "W, words",
    [
        (np.ones((3, 14)), ["(3, 14)", "(n, 15)"]),
        (np.ones(15), ["(15,)", "W[None, :]"]),
        (np.ones((2, 3, 15)), ["(2, 3, 15)"]),
        ([["a"] * 15], ["not an array of numbers"]),
        ({"q": np.ones((2, 11))}, ["`r`"]),
        ({"q": np.ones((2, 11)), "r": np.ones((3, 4))}, ["(2, 11)", "(3, 4)"]),
    ],
)
def test_a_wrong_shape_raises_value_error(model, W, words):
    with pytest.raises(ValueError) as e:
        model.evaluate(W)
    for w in words:
        assert w in str(e.value), str(e.value)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -1.0, 0.0])
def test_nan_or_non_positive_weights_raise_value_error(model, bad):
    W = np.ones((5, 15))
    W[3, 7] = bad
    with pytest.raises(ValueError, match=r"W\[3, 7\] \(q8\)"):
        model.evaluate(W)
    with pytest.raises(ValueError, match="q8"):
        model.gain(W[3, :11], W[3, 11:])
    with pytest.raises(ValueError, match="q8"):
        model.margins(W[3, :11], W[3, 11:])


def test_bad_threads_and_gain_lengths_raise_value_error(model):
    with pytest.raises(ValueError, match="threads"):
        model.evaluate(np.ones((1, 15)), threads=0)
    with pytest.raises(ValueError, match="expected 11"):
        model.gain(np.ones(10), np.ones(4))


@pytest.mark.parametrize("in_pool", [False, True])
def test_a_rust_panic_is_a_runtime_error_not_a_crash(in_pool):
    with pytest.raises(RuntimeError, match="internal error in a test hook.*a test panic"):
        hmas._hmas._panic_inside(in_pool)
    # The module still works after it.
    assert hmas.Model().evaluate(np.ones((2, 15)))["h"].shape == (2,)


def test_two_python_threads_evaluate_at_the_same_time(model):
    """The GIL is released: a short batch started while a long one runs in another thread
    finishes first, and the main thread keeps running Python meanwhile."""
    W = log_uniform(model, 800, seed=1)
    done = {}

    def run(name, rows):
        t0 = time.perf_counter()
        model.evaluate(rows, threads=1)
        done[name] = (t0, time.perf_counter())

    long = threading.Thread(target=run, args=("long", W))
    long.start()
    time.sleep(0.05)
    short = threading.Thread(target=run, args=("short", W[:4]))
    short.start()
    ticks = []
    while long.is_alive():
        ticks.append(time.perf_counter())
        time.sleep(0.001)
    long.join()
    short.join()
    (l0, l1), (s0, s1) = done["long"], done["short"]
    assert l0 < s0 and s1 < l1, done
    gaps = np.diff(ticks)
    assert l1 - l0 > 0.2, "the long batch is too short to show anything"
    assert len(ticks) > 20 and gaps.max() < 0.25 * (l1 - l0), (len(ticks), gaps.max(), l1 - l0)
