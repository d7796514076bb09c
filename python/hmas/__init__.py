"""hmas in Python: the evaluator of hmas's active air-suspension design, in-process.

    import numpy as np, hmas
    m = hmas.Model()                                  # the embedded defaults
    W = 10.0 ** np.random.default_rng(1).uniform(0, 15, (100, 15))
    out = m.evaluate(W)                               # a dict of arrays, one row per weight set
    print(out["h"][out["feasible"]].min())

A weight set is q1..q11 (on z̈_s, e1..e4, F_d1..F_d4, φ̈, θ̈) then r1..r4 (the four actuator
forces), as in `hmas evaluate`. The evaluation runs on hmas's rayon pool with the GIL released,
and gives the same bits as `hmas evaluate` for the same weights and config. docs/python.md.
"""

import os

import numpy as np

from . import _hmas

__all__ = ["Model", "STATUS_NAMES"]

#: The names of `evaluate`'s status codes ("ok", "care_failed", "response_failed").
STATUS_NAMES = tuple(_hmas.STATUS_NAMES)

_N_W = _hmas.N_WEIGHTS


def _looks_like_toml(s):
    return "\n" in s or "=" in s or s.lstrip().startswith("[")


class Model:
    """hmas's evaluator for one configuration.

    `config`: None (the embedded defaults), a TOML text holding only what differs from them (as
    a `--config` file does), or the path of such a file (a `str` that is not TOML text, or an
    `os.PathLike`). The file is layered and validated as by the `hmas` executable: an unknown
    key, an out-of-range value or a bad `[ga]`/`[pareto]` section raises `ValueError` naming
    the field, and values outside a passenger car's plausible range are refused unless
    `allow_implausible`.
    """

    def __init__(self, config=None, *, allow_implausible=False):
        if config is None or (isinstance(config, str) and _looks_like_toml(config)):
            self._core = _hmas.Core.from_text(config, allow_implausible)
        elif isinstance(config, (str, os.PathLike)):
            self._core = _hmas.Core.from_path(os.fspath(config), allow_implausible)
        else:
            raise ValueError(
                f"config must be None, a TOML text or a path, not {type(config).__name__}"
            )
        self.index_names = tuple(self._core.index_names())
        self.comfort_names = tuple(self._core.comfort_names())
        self.knob_names = tuple(self._core.knob_names())
        self.objective_names = tuple(self._core.objective_names())
        self.objective_reference = np.array(self._core.objective_reference())
        self.w_min, self.w_max = self._core.weight_bounds()
        caps, comfort_caps = self._core.caps()
        #: The caps c of the 11 indices and of the ISO 2631-1 ones (inf: no cap).
        self.caps = caps
        self.comfort_caps = comfort_caps

    @property
    def config(self):
        """The complete configuration as TOML text (what `hmas config --config F` resolves)."""
        return self._core.config_text()

    @property
    def passive_rms(self):
        """The passive suspension's RMS of the 11 indices (`index_names`), at the first
        operating condition; `passive_rms_by_condition` has one row per condition."""
        return self._core.passive_rms()[0]

    @property
    def passive_rms_by_condition(self):
        return self._core.passive_rms()

    @property
    def n_weights(self):
        """Columns of W: the 15 weights, and the tuned filter knobs (`knob_names`) if any."""
        return _N_W + len(self.knob_names)

    def weights_matrix(self, W):
        """W as the (n, 15) or (n, 15 + knobs) float64 array `evaluate` takes: an array, or a
        dict of `q` (n, 11) and `r` (n, 4) arrays (and one (n,) array per tuned knob)."""
        if isinstance(W, dict):
            missing = [k for k in ("q", "r") if k not in W]
            if missing:
                raise ValueError(f"W as a dict needs the arrays `q` (n, 11) and `r` (n, 4): {missing} missing")
            q = np.atleast_2d(np.asarray(W["q"], dtype=np.float64))
            r = np.atleast_2d(np.asarray(W["r"], dtype=np.float64))
            if q.ndim != 2 or r.ndim != 2 or q.shape[1] != 11 or r.shape[1] != 4 or len(q) != len(r):
                raise ValueError(
                    f"W: q has shape {q.shape} and r {r.shape}, expected (n, 11) and (n, 4)"
                )
            cols = [q, r]
            unknown = set(W) - {"q", "r", *self.knob_names}
            if unknown:
                raise ValueError(
                    f"W: unknown keys {sorted(unknown)} (q, r and the tuned knobs {list(self.knob_names)})"
                )
            given = [k for k in self.knob_names if k in W]
            if given and len(given) != len(self.knob_names):
                raise ValueError(f"W: give every tuned knob {list(self.knob_names)} or none")
            for k in given:
                cols.append(np.asarray(W[k], dtype=np.float64).reshape(len(q), 1))
            W = np.hstack(cols)
        try:
            a = np.ascontiguousarray(W, dtype=np.float64)
        except (TypeError, ValueError) as e:
            raise ValueError(f"W is not an array of numbers: {e}") from None
        if a.ndim != 2:
            raise ValueError(
                f"W has shape {a.shape}: expected (n, {_N_W}), one weight set q1..q11, r1..r4 "
                f"per row (W[None, :] for a single set)"
            )
        return a

    def evaluate(self, W, threads=None):
        """Evaluates every weight set of W (see `weights_matrix`) on `threads` threads (None:
        one per core) with the GIL released. Returns a dict of arrays, one row per set:

        h, fitness, violation, margin (n,); feasible (n,) bool; status (n,) str and
        status_code (n,) int; rms, ratios (n, 11) in `index_names` order; force_rms,
        force_peak, force_rate_rms, power_pos (n, 4); comfort, comfort_ratios (n, 4) in
        `comfort_names` order; objectives (n, m), the `[pareto]` objectives
        (`objective_names`). A failed evaluation has NaN values and status != "ok".
        """
        if threads is None:
            threads = 0
        elif isinstance(threads, bool) or not isinstance(threads, (int, np.integer)) or threads < 1:
            raise ValueError(f"threads must be None or an integer >= 1, not {threads!r}")
        out = self._core.evaluate(self.weights_matrix(W), int(threads))
        out["status"] = np.array(STATUS_NAMES, dtype=object)[out["status_code"]].astype(str)
        return out

    def gain(self, q, r):
        """The LQR design of one weight set (q: 11, r: 4), as `hmas gain` exports it: K (4 × n),
        X (n × n), poles (complex, of A − B_u K), residual, and the design plant A, B_u, B_w,
        C, D_u, D_w with the names of its states, controls, disturbances and outputs."""
        d = self._core.gain(_vector(q, 11, "q"), _vector(r, 4, "r"))
        d["poles"] = np.array([complex(re, im) for re, im in d["poles"]])
        return d

    def margins(self, q, r):
        """The stability margins of the weight set's gain on the design plant, by the config's
        law (docs/model.md §14): `alpha` (the multiloop disk margin at the plant input),
        `input` (multiloop, unstructured, one loop at a time), `output` for LQG, and whether
        α ≥ 2/3."""
        return self._core.margins(_vector(q, 11, "q"), _vector(r, 4, "r"))


def _vector(v, n, name):
    a = np.asarray(v, dtype=np.float64).ravel()
    if a.shape != (n,):
        raise ValueError(f"{name} has {a.size} values, expected {n}")
    return [float(x) for x in a]
