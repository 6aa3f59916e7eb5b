#!/usr/bin/env python3
"""Convert between MANO's pickle format and the tpgp-rs hand-model file (HDF5).

    python3 scripts/mano_pkl.py import MANO_RIGHT.pkl out.h5   # licensed MANO -> our schema
    python3 scripts/mano_pkl.py export model.h5 out.pkl        # our schema -> MANO-format pickle

Needs numpy and h5py (`cargo xtask import-mano` provides both). chumpy is NOT needed:
MANO's pickle holds chumpy `Ch` objects (shapedirs, sometimes others); they are read
through a small stand-in class that keeps their array. scipy is not needed either:
the sparse J_regressor is expanded from its CSC/CSR fields. The export writes plain
numpy arrays (and a scipy sparse J_regressor when scipy is installed) so that smplx and
manopth load it.

Exit status 2 with a message naming the file and the key on any malformed input.
"""
import io
import pickle
import pickletools
import sys

import numpy as np

FORMAT = "tpgp-hand-model"
PARENTS = [-1, 0, 1, 2, 0, 4, 5, 0, 7, 8, 0, 10, 11, 0, 13, 14]
TIPS = [745, 317, 444, 556, 673]  # manopth's right-hand tip ids
WRIST_RING = [108, 79, 78, 121, 214, 215, 279, 239, 234, 92, 38, 122, 118, 117, 119, 120]


class Fail(Exception):
    pass


class _Stub:
    """Stands in for chumpy.Ch and scipy sparse matrices while unpickling."""

    def __init__(self, *args, **kwargs):
        self._args = args

    def __setstate__(self, state):
        if isinstance(state, tuple) and len(state) == 2 and isinstance(state[1], dict):
            state = state[1]
        if isinstance(state, dict):
            self.__dict__.update(state)
        else:
            self._state = state


# What a MANO pickle (Python 2, chumpy, scipy) and our export refer to: numpy's array
# reconstruction and a few inert builtins. A pickle can name any callable and have it
# called while loading, so anything else is refused before it is imported.
_ALLOWED = {
    ("numpy", "ndarray"),
    ("numpy", "dtype"),
    ("numpy.core.multiarray", "_reconstruct"),
    ("numpy.core.multiarray", "scalar"),
    ("numpy._core.multiarray", "_reconstruct"),
    ("numpy._core.multiarray", "scalar"),
    ("numpy.core.numeric", "_frombuffer"),
    ("numpy._core.numeric", "_frombuffer"),
    ("copyreg", "_reconstructor"),
    ("copy_reg", "_reconstructor"),
    ("builtins", "object"),
    ("__builtin__", "object"),
    ("builtins", "set"),
    ("builtins", "frozenset"),
    ("builtins", "bytearray"),
    ("builtins", "complex"),
    ("_codecs", "encode"),
}


class _Unpickler(pickle.Unpickler):
    def find_class(self, module, name):
        if module.startswith("chumpy") or module.startswith("scipy.sparse"):
            cls = type(name, (_Stub,), {"_module": module})
            return cls
        if (module, name) not in _ALLOWED:
            raise Fail(f"refers to {module}.{name}, which a MANO model file never holds "
                       "(refused: loading a pickle can run the code it names)")
        return super().find_class(module, name)


def to_array(value, key):
    """numpy array from an ndarray, a chumpy stand-in or a scipy-sparse stand-in."""
    if isinstance(value, np.ndarray):
        return value
    if isinstance(value, _Stub):
        d = value.__dict__
        if {"data", "indices", "indptr"} <= d.keys():
            return sparse_to_dense(value, d, key)
        if "x" in d and isinstance(d["x"], np.ndarray):
            return d["x"]
        arrays = [v for v in d.values() if isinstance(v, np.ndarray)]
        if len(arrays) == 1:
            return arrays[0]
        raise Fail(f"`{key}` is a {type(value).__name__} object without a readable array")
    if hasattr(value, "toarray"):
        return value.toarray()
    try:
        return np.asarray(value)
    except Exception as e:  # noqa: BLE001
        raise Fail(f"`{key}` is not an array ({type(value).__name__}: {e})")


# The most values one array may hold when it is built here (MANO's largest, posedirs,
# holds 315 090): a damaged shape must not allocate gigabytes.
MAX_VALUES = 50_000_000


def sparse_to_dense(value, d, key):
    """The dense array of a scipy CSC/CSR stand-in, every field checked first."""
    shape = d.get("_shape", d.get("shape"))
    try:
        rows, cols = (int(x) for x in shape)
        data, indices, indptr = (np.asarray(d[k]) for k in ("data", "indices", "indptr"))
    except Exception as e:  # noqa: BLE001
        raise Fail(f"`{key}` is a sparse matrix with unreadable fields ({type(e).__name__}: {e})")
    if rows < 0 or cols < 0 or rows * cols > MAX_VALUES:
        raise Fail(f"`{key}` is a sparse matrix of shape {rows} x {cols}")
    csc = type(value).__name__.startswith("csc")
    outer, inner = (cols, rows) if csc else (rows, cols)
    ok = (
        data.ndim == 1 and indices.ndim == 1 and indptr.ndim == 1
        and indices.dtype.kind in "iu" and indptr.dtype.kind in "iu"
        and data.dtype.kind in "biuf"
        and len(indptr) == outer + 1 and len(indices) == len(data)
        and (len(indptr) == 0 or (indptr[0] == 0 and indptr[-1] == len(data)))
        and bool(np.all(np.diff(indptr.astype(np.int64)) >= 0))
        and bool(np.all((indices >= 0) & (indices < inner)))
    )
    if not ok:
        raise Fail(f"`{key}` is a sparse matrix whose index arrays do not fit its shape {rows} x {cols}")
    dense = np.zeros((rows, cols), dtype=np.float64)
    for k in range(outer):
        lo, hi = int(indptr[k]), int(indptr[k + 1])
        if csc:
            dense[indices[lo:hi], k] = data[lo:hi]
        else:
            dense[k, indices[lo:hi]] = data[lo:hi]
    return dense


_MEMO_OPS = {"PUT", "BINPUT", "LONG_BINPUT", "GET", "BINGET", "LONG_BINGET"}


def check_opcodes(raw):
    """Walks the pickle's opcodes before it is loaded. CPython's unpickler grows its memo
    to the largest index an opcode names, so five bytes could claim gigabytes: an index
    beyond the file's length (more than any real pickle can use) is refused."""
    try:
        for op, arg, _ in pickletools.genops(raw):
            if op.name in _MEMO_OPS and isinstance(arg, int) and not 0 <= arg <= len(raw):
                raise Fail(f"not a readable pickle (memo index {arg} in a {len(raw)}-byte file)")
    except Fail:
        raise
    except Exception as e:  # noqa: BLE001
        raise Fail(f"not a readable pickle ({type(e).__name__}: {e})")


def read_pickle(path):
    try:
        with open(path, "rb") as f:
            raw = f.read()
    except OSError as e:
        raise Fail(f"cannot read: {e}")
    check_opcodes(raw)
    try:
        data = _Unpickler(io.BytesIO(raw), encoding="latin1").load()
    except Fail:
        raise
    except Exception as e:  # noqa: BLE001
        raise Fail(f"not a readable pickle ({type(e).__name__}: {e})")
    if not isinstance(data, dict):
        raise Fail(f"holds a {type(data).__name__}, expected MANO's dict of arrays")
    return data


def need(data, key, ndim, shape=None):
    if key not in data:
        raise Fail(f"key `{key}` is missing (keys: {', '.join(sorted(map(str, data)))})")
    a = to_array(data[key], key)
    if a.ndim != ndim or (shape and any(s is not None and s != t for s, t in zip(shape, a.shape))):
        want = "[" + ", ".join("*" if s is None else str(s) for s in (shape or [None] * ndim)) + "]"
        raise Fail(f"`{key}` has shape {list(a.shape)}, expected {want}")
    if a.dtype.kind == "f" and not np.all(np.isfinite(a)):
        raise Fail(f"`{key}` contains NaN or infinite values")
    return a


def vertex_ids(value, key, nv):
    """A 1-D list of vertex indices, each within the mesh's nv vertices."""
    a = to_array(value, key)
    if a.ndim != 1 or (a.size and a.dtype.kind not in "iu"):
        raise Fail(f"`{key}` is not a list of vertex indices (shape {list(a.shape)}, {a.dtype})")
    if a.size and (a.min() < 0 or a.max() >= nv):
        raise Fail(f"`{key}` refers to vertex {a.max() if a.max() >= nv else a.min()}, but v_template has {nv}")
    return [int(t) for t in a]


def cmd_import(src, dst):
    import h5py

    d = read_pickle(src)
    v = need(d, "v_template", 2, [None, 3]).astype(np.float64)
    nv = v.shape[0]
    faces = need(d, "f", 2, [None, 3]).astype(np.int64)
    if faces.min() < 0 or faces.max() >= nv:
        raise Fail(f"`f` references vertex {faces.max()}, but v_template has {nv}")
    weights = need(d, "weights", 2, [nv, 16]).astype(np.float64)
    jreg = need(d, "J_regressor", 2, [16, nv]).astype(np.float64)
    kin = need(d, "kintree_table", 2, [2, 16]).astype(np.int64)
    parents = [int(p) for p in kin[0]]
    parents[0] = -1
    if parents != PARENTS:
        raise Fail(f"`kintree_table` gives parents {parents}, expected MANO's {PARENTS}")
    shapedirs = need(d, "shapedirs", 3, [nv, 3, None]).astype(np.float64)
    posedirs = need(d, "posedirs", 3, [nv, 3, 135]).astype(np.float64)
    comps = need(d, "hands_components", 2, [None, 45]).astype(np.float64)
    mean = need(d, "hands_mean", 1, [45]).astype(np.float64)
    tips = TIPS if nv == 778 else None
    if "tip_ids" in d:
        tips = vertex_ids(d["tip_ids"], "tip_ids", nv)
    if tips is None:
        raise Fail(f"not the 778-vertex MANO mesh ({nv} vertices) and no `tip_ids` key")
    ring = WRIST_RING if nv == 778 else vertex_ids(d.get("wrist_ring", np.zeros(0, dtype=np.int64)), "wrist_ring", nv)
    name = "mano-right" if nv == 778 else d.get("name", "imported")
    if not isinstance(name, str) or not 0 < len(name) <= 200 or not name.isprintable():
        raise Fail("`name` is not a short printable string")
    tmp = dst + ".tmp"
    with h5py.File(tmp, "w") as h:
        h["v_template"] = v
        h["faces"] = faces.astype(np.uint32)
        h["weights"] = weights
        h["J_regressor"] = jreg
        h["kintree_parents"] = np.array(PARENTS, dtype=np.int64)
        h["tip_ids"] = np.array(tips, dtype=np.uint32)
        h["shapedirs"] = shapedirs
        if np.any(posedirs):
            h["posedirs"] = posedirs
        h["hands_components"] = comps
        h["hands_mean"] = mean
        if len(ring):
            h["wrist_ring"] = np.array(ring, dtype=np.uint32)
        h.attrs["format"] = FORMAT
        h.attrs["version"] = np.int64(1)
        h.attrs["name"] = name
        h.attrs["units"] = "m"
    import os

    os.replace(tmp, dst)
    print(f"{src} -> {dst}: {nv} vertices, {faces.shape[0]} faces, {shapedirs.shape[2]} betas, "
          f"{comps.shape[0]} PCA components")


def cmd_export(src, dst):
    import h5py

    try:
        h = h5py.File(src, "r")
    except OSError as e:
        raise Fail(f"not a readable HDF5 file ({e})")
    with h:
        if h.attrs.get("format") != FORMAT:
            raise Fail(f"attribute `format` is not {FORMAT!r}")
        v = h["v_template"][:]
        nv = v.shape[0]
        nb = h["shapedirs"].shape[2] if "shapedirs" in h else 10
        out = {
            "v_template": v,
            "f": h["faces"][:].astype(np.uint32),
            "weights": h["weights"][:],
            "kintree_table": np.array([[4294967295] + PARENTS[1:], list(range(16))], dtype=np.int64),
            "shapedirs": h["shapedirs"][:] if "shapedirs" in h else np.zeros((nv, 3, nb)),
            "posedirs": h["posedirs"][:] if "posedirs" in h else np.zeros((nv, 3, 135)),
            "hands_components": h["hands_components"][:] if "hands_components" in h else np.eye(45),
            "hands_mean": h["hands_mean"][:] if "hands_mean" in h else np.zeros(45),
            "hands_coeffs": np.zeros((1, 45)),
            "tip_ids": h["tip_ids"][:].astype(np.int64),
            "bs_style": "lbs",
            "bs_type": "lrotmin",
        }
        jreg = h["J_regressor"][:]
    try:
        import scipy.sparse

        out["J_regressor"] = scipy.sparse.csc_matrix(jreg)
    except ImportError:
        out["J_regressor"] = jreg
    with open(dst, "wb") as f:
        pickle.dump(out, f, protocol=2)
    print(f"{src} -> {dst}: MANO-format pickle, {nv} vertices")


def main(argv):
    if len(argv) != 4 or argv[1] not in ("import", "export"):
        print(__doc__, file=sys.stderr)
        return 2
    cmd, src, dst = argv[1:]
    try:
        (cmd_import if cmd == "import" else cmd_export)(src, dst)
    except Fail as e:
        print(f"error: {src}: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
