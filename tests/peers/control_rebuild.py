"""python-control rebuilds K from hmas's exports as they are (#26 item 6): the npz through the
lines of docs/export.md, the MATLAB script's arrays read as numbers. control.lqr refuses a
weight matrix that is not symmetric, so this also checks that Q_c and R_c are exactly symmetric.

usage: python control_rebuild.py DESIGN.npz DESIGN.m
Prints one JSON line with the relative differences; exits 1 if one exceeds 1e-6.
"""

import json
import re
import sys

import numpy as np
import control


def m_arrays(path):
    """NAME = [ ... ]; blocks of an hmas .m script, as NumPy arrays."""
    text = open(path).read()
    out = {}
    for m in re.finditer(r"^(\w+) = \[(.*?)\];", text, re.S | re.M):
        rows = [r.split() for r in m.group(2).split(";") if r.strip()]
        try:
            out[m.group(1)] = np.array([[float(x) for x in r] for r in rows])
        except ValueError:
            pass  # names and complex poles
    return out


def main():
    npz_path, m_path = sys.argv[1:3]
    # docs/export.md, as written there:
    d = np.load(npz_path)
    K, X, E = control.lqr(d["A"], d["B_u"], d["Q_c"], d["R_c"], d["N_c"])
    res = {"npz": float(np.linalg.norm(K - d["K"]) / np.linalg.norm(d["K"]))}
    m = m_arrays(m_path)
    K2, _, _ = control.lqr(m["A"], m["B_u"], m["Q_c"], m["R_c"], m["N_c"])
    res["m"] = float(np.linalg.norm(K2 - m["K"]) / np.linalg.norm(m["K"]))
    res["m_vs_npz_K"] = float(np.linalg.norm(m["K"] - d["K"]) / np.linalg.norm(d["K"]))
    print(json.dumps(res))
    sys.exit(0 if all(v < 1e-6 for v in res.values()) else 1)


if __name__ == "__main__":
    main()
