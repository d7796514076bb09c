import json
import os
import pathlib
import subprocess

import numpy as np
import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]


def hmas_bin():
    """The `hmas` executable the module is compared with: $HMAS_BIN, else the workspace's
    release build."""
    env = os.environ.get("HMAS_BIN")
    if env:
        return env
    target = os.environ.get("CARGO_TARGET_DIR", str(ROOT / "target"))
    p = pathlib.Path(target) / "release" / "hmas"
    if not p.exists():
        raise RuntimeError(
            f"{p} not found: build it (cargo build --release -p hmas-coordinator --bin hmas) "
            "or set HMAS_BIN"
        )
    return str(p)


def run_hmas_evaluate(W, config_text=None, threads=2, tmp_path=None):
    """`hmas evaluate` of the rows of W (q1..q11, r1..r4): one dict per line."""
    lines = "".join(
        json.dumps({"q": [float(x) for x in w[:11]], "r": [float(x) for x in w[11:15]]}) + "\n"
        for w in W
    )
    args = [hmas_bin(), "evaluate", "--input", "-", "--threads", str(threads)]
    if config_text is not None:
        cfg = tmp_path / "config.toml"
        cfg.write_text(config_text)
        args += ["--config", str(cfg)]
    p = subprocess.run(args, input=lines.encode(), capture_output=True)
    assert p.returncode == 0, p.stderr.decode()
    return [json.loads(l) for l in p.stdout.decode().splitlines()]


def log_uniform(model, n, seed):
    rng = np.random.default_rng(seed)
    lo, hi = np.log10(model.w_min), np.log10(model.w_max)
    return 10.0 ** rng.uniform(lo, hi, (n, 15))


@pytest.fixture(scope="session")
def model():
    import hmas

    return hmas.Model()
