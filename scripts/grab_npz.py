#!/usr/bin/env python3
"""GRAB sequences (pickled npz) <-> plain arrays, for `cargo xtask prepare-grab`.

GRAB (https://grab.is.tue.mpg.de) stores each sequence as `s{1..10}/{object}_{intent}_{k}.npz`
whose entries `rhand`, `object`, ... are pickled Python dicts (`np.load(f, allow_pickle=True)`);
Rust cannot read pickles, so this script does only that and nothing else:

    grab_npz.py read GRAB_DIR OUT.h5
        Every s*/*.npz under GRAB_DIR -> one HDF5 file (numpy + h5py), one group per
        sequence `seq/{k}` with the arrays as they are in the npz (no resampling, no
        filtering; the Rust side does the protocol):
          rhand_global_orient [N, 3], rhand_transl [N, 3], rhand_fullpose [N, 45] (when
          present), rhand_hand_pose [N, K] (the PCA coefficients, when present),
          object_global_orient [N, 3], object_transl [N, 3];
          attributes file, subject, object, intent, framerate, object_mesh, rhand_vtemp.
        Root attributes: format = "tpgp-grab-raw", version = 1, grab_dir.
        A file without an entry the protocol needs is an error naming the file and entry.

    grab_npz.py fixture SPEC.json GRAB_DIR
        Writes a GRAB-format tree from a JSON spec (the project's tests make one with known
        poses): for each sequence the npz with pickled dicts laid out exactly as GRAB's
        (`rhand.params.{global_orient, hand_pose, transl, fullpose}`, `object.params.
        {global_orient, transl}`, `object.object_mesh`, `framerate`, `n_frames`, ...).

Exit status 2 with a one-line message on bad input.
"""
import glob
import json
import os
import sys

import numpy as np


def fail(msg):
    print(f"grab_npz.py: {msg}", file=sys.stderr)
    sys.exit(2)


def entry(d, path, where):
    for k in path.split("."):
        if not isinstance(d, dict) or k not in d:
            fail(f"{where}: no `{path}` (is this a GRAB sequence file?)")
        d = d[k]
    return d


def item(npz, key, where):
    if key not in npz.files:
        fail(f"{where}: no entry `{key}` (is this a GRAB sequence file?)")
    v = npz[key]
    return v.item() if v.dtype == object else v


def read(grab_dir, out):
    import h5py

    files = sorted(glob.glob(os.path.join(grab_dir, "s*", "*.npz")))
    if not files:
        fail(f"{grab_dir}: no s*/*.npz sequence files (expected GRAB's grab/s1 ... s10)")
    tmp = out + ".partial"
    with h5py.File(tmp, "w") as f:
        f.attrs["format"] = "tpgp-grab-raw"
        f.attrs["version"] = 1
        f.attrs["grab_dir"] = os.path.abspath(grab_dir)
        for k, path in enumerate(files):
            where = os.path.relpath(path, grab_dir)
            try:
                npz = np.load(path, allow_pickle=True)
            except Exception as e:  # noqa: BLE001 - any unreadable file is reported
                fail(f"{where}: not a readable npz ({e})")
            rh, ob = item(npz, "rhand", where), item(npz, "object", where)
            g = f.create_group(f"seq/{k}")
            g.attrs["file"] = where
            g.attrs["subject"] = str(item(npz, "sbj_id", where))
            g.attrs["object"] = str(item(npz, "obj_name", where))
            g.attrs["intent"] = str(item(npz, "motion_intent", where))
            g.attrs["framerate"] = float(item(npz, "framerate", where))
            g.attrs["object_mesh"] = str(entry(ob, "object_mesh", where))
            g.attrs["rhand_vtemp"] = str(rh.get("vtemp", ""))
            for name, src, d in [
                ("rhand_global_orient", rh, "params.global_orient"),
                ("rhand_transl", rh, "params.transl"),
                ("object_global_orient", ob, "params.global_orient"),
                ("object_transl", ob, "params.transl"),
            ]:
                g[name] = np.asarray(entry(src, d, where), dtype=np.float64)
            params = entry(rh, "params", where)
            if "fullpose" in params:
                g["rhand_fullpose"] = np.asarray(params["fullpose"], dtype=np.float64)
            if "hand_pose" in params:
                g["rhand_hand_pose"] = np.asarray(params["hand_pose"], dtype=np.float64)
            if "fullpose" not in params and "hand_pose" not in params:
                fail(f"{where}: rhand.params has neither `fullpose` nor `hand_pose`")
    os.replace(tmp, out)
    print(f"{len(files)} sequences -> {out}")


def fixture(spec_path, grab_dir):
    spec = json.load(open(spec_path))
    for s in spec["sequences"]:
        n = len(s["rhand_transl"])
        arr = lambda key: np.asarray(s[key], dtype=np.float32)  # noqa: E731 - GRAB stores f32
        params = {"global_orient": arr("rhand_global_orient"), "transl": arr("rhand_transl")}
        if "rhand_fullpose" in s:
            params["fullpose"] = arr("rhand_fullpose")
        if "rhand_hand_pose" in s:
            params["hand_pose"] = arr("rhand_hand_pose")
        rhand = {"params": params, "vtemp": f"tools/subject_meshes/male/{s['subject']}_rhand.ply"}
        obj = {
            "params": {
                "global_orient": arr("object_global_orient"),
                "transl": arr("object_transl"),
            },
            "object_mesh": f"tools/object_meshes/contact_meshes/{s['object']}.ply",
        }
        path = os.path.join(grab_dir, s["subject"], f"{s['object']}_{s['intent']}_{s['take']}.npz")
        os.makedirs(os.path.dirname(path), exist_ok=True)
        np.savez(
            path,
            gender="male",
            sbj_id=s["subject"],
            obj_name=s["object"],
            motion_intent=s["intent"],
            framerate=np.float64(s["framerate"]),
            n_frames=n,
            rhand=rhand,
            object=obj,
        )


if __name__ == "__main__":
    if len(sys.argv) == 4 and sys.argv[1] == "read":
        read(sys.argv[2], sys.argv[3])
    elif len(sys.argv) == 4 and sys.argv[1] == "fixture":
        fixture(sys.argv[2], sys.argv[3])
    else:
        fail("usage: grab_npz.py read GRAB_DIR OUT.h5 | fixture SPEC.json GRAB_DIR")
