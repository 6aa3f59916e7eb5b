#!/usr/bin/env python3
"""Coverage-guided fuzzing of the MANO pickle importer (`mano_pkl.py import`) with atheris,
libFuzzer for Python. `cargo xtask fuzz --coverage` installs atheris and runs it.

    python3 scripts/fuzz_mano_pkl.py CORPUS [SEEDS] [libFuzzer flags: -runs=N -max_total_time=S ...]
    python3 scripts/fuzz_mano_pkl.py --write-seeds DIR

Each input is written to a file and imported as `mano_pkl.py import FILE OUT.h5` does it.
A refusal (`Fail`, the message naming the file and key) is the expected answer to a damaged
file; any other exception, a crash, a hang or running out of memory is a finding, which
libFuzzer saves (`-artifact_prefix=`). The seeds are small MANO-format pickles made here:
one with plain numpy arrays (as our export writes), one with chumpy and scipy-sparse
objects (as MANO_RIGHT.pkl holds them; stand-in classes, neither package is needed).
"""
import contextlib
import io
import os
import pickle
import sys
import tempfile
import types

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
PARENTS = [-1, 0, 1, 2, 0, 4, 5, 0, 7, 8, 0, 10, 11, 0, 13, 14]


def small_model(nv=8, betas=2):
    """A MANO-format dict for an nv-vertex hand (tip_ids and wrist_ring given)."""
    rng = np.random.default_rng(0)
    v = rng.normal(0, 0.05, (nv, 3))
    faces = np.array([[i, (i + 1) % nv, (i + 2) % nv] for i in range(nv)], dtype=np.uint32)
    w = np.zeros((nv, 16))
    w[np.arange(nv), np.arange(nv) % 16] = 1.0
    jreg = np.zeros((16, nv))
    jreg[np.arange(16), np.arange(16) % nv] = 1.0
    return {
        "v_template": v,
        "f": faces,
        "weights": w,
        "J_regressor": jreg,
        "kintree_table": np.array([[4294967295] + PARENTS[1:], list(range(16))], dtype=np.int64),
        "shapedirs": rng.normal(0, 1e-3, (nv, 3, betas)),
        "posedirs": np.zeros((nv, 3, 135)),
        "hands_components": np.eye(45)[:6],
        "hands_mean": np.full(45, 0.1),
        "tip_ids": np.arange(5) % nv,
        "wrist_ring": np.arange(3),
        "name": "fuzz-hand",
    }


def chumpy_seed():
    """The small model with shapedirs as a chumpy `Ch` and J_regressor as a scipy CSC
    matrix, pickled by Python's protocol 2 as MANO's file was (stand-in classes)."""
    ch = types.ModuleType("chumpy.ch")
    sys.modules.setdefault("chumpy", types.ModuleType("chumpy"))
    sys.modules["chumpy.ch"] = ch

    class Ch:
        def __init__(self, x):
            self.x = x

    Ch.__module__, Ch.__qualname__ = "chumpy.ch", "Ch"
    ch.Ch = Ch
    sp = types.ModuleType("scipy.sparse._csc")
    for m in ("scipy", "scipy.sparse"):
        sys.modules.setdefault(m, types.ModuleType(m))
    sys.modules["scipy.sparse._csc"] = sp

    class csc_matrix:
        def __init__(self, dense):
            self._shape = dense.shape
            data, indices, indptr = [], [], [0]
            for c in range(dense.shape[1]):
                nz = np.nonzero(dense[:, c])[0]
                indices += list(nz)
                data += list(dense[nz, c])
                indptr.append(len(indices))
            self.data, self.indices, self.indptr = map(np.array, (data, indices, indptr))

    csc_matrix.__module__, csc_matrix.__qualname__ = "scipy.sparse._csc", "csc_matrix"
    sp.csc_matrix = csc_matrix
    d = small_model()
    d["shapedirs"] = Ch(d["shapedirs"])
    d["J_regressor"] = csc_matrix(d["J_regressor"])
    try:
        return pickle.dumps(d, protocol=2)
    finally:
        for m in ("chumpy", "chumpy.ch", "scipy.sparse._csc"):
            sys.modules.pop(m, None)


def seeds():
    return [pickle.dumps(small_model(), protocol=2), chumpy_seed(),
            pickle.dumps(small_model(nv=5, betas=1), protocol=4)]


def write_seeds(folder):
    os.makedirs(folder, exist_ok=True)
    for k, s in enumerate(seeds()):
        with open(os.path.join(folder, f"seed-{k}.pkl"), "wb") as f:
            f.write(s)


def main(argv):
    if len(argv) == 3 and argv[1] == "--write-seeds":
        write_seeds(argv[2])
        return 0
    import atheris
    import pickletools  # noqa: F401  (imported first: atheris's instrumentation breaks it)

    with atheris.instrument_imports():
        import mano_pkl
    scratch = tempfile.mkdtemp(prefix="tpgp-fuzz-pkl-")
    src, dst = os.path.join(scratch, "in.pkl"), os.path.join(scratch, "out.h5")
    # Every seed must import: the run starts from valid files.
    for s in seeds():
        with open(src, "wb") as f:
            f.write(s)
        with contextlib.redirect_stdout(io.StringIO()):
            mano_pkl.cmd_import(src, dst)

    def one(data):
        with open(src, "wb") as f:
            f.write(data)
        with contextlib.redirect_stdout(io.StringIO()):
            try:
                mano_pkl.cmd_import(src, dst)
            except mano_pkl.Fail:
                pass

    atheris.Setup(argv, one)
    atheris.Fuzz()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
