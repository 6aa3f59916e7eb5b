#!/usr/bin/env python3
"""Reference outputs of smplx's MANO layer for a MANO-format pickle.

    python3 scripts/smplx_parity.py MODEL.pkl POSES.json OUT.json

POSES.json is a list of {transl, global_orient, hand_pose (45), betas (10)}; OUT.json
gets, per pose, smplx's vertices and its 16 kinematic joints (metres, flat_hand_mean,
no PCA, float64). `cargo xtask parity` installs torch and smplx into the cache and
runs the comparison test that uses this script; the result is recorded in README.md.
"""
import json
import sys

import numpy as np
import torch
import smplx


def main(model, poses_path, out_path):
    poses = json.load(open(poses_path))
    layer = smplx.MANO(model_path=model, is_rhand=True, use_pca=False, flat_hand_mean=True,
                       num_betas=10, dtype=torch.float64)
    t = lambda key: torch.tensor(np.array([p[key] for p in poses]), dtype=torch.float64)
    with torch.no_grad():
        out = layer(global_orient=t("global_orient"), hand_pose=t("hand_pose"), betas=t("betas"),
                    transl=t("transl"), return_verts=True)
    # smplx appends 5 fingertips with its own vertex ids after the 16 kinematic joints.
    res = [{"vertices": v.tolist(), "joints": j[:16].tolist()}
           for v, j in zip(out.vertices.numpy(), out.joints.numpy())]
    json.dump({"smplx": smplx.__version__ if hasattr(smplx, "__version__") else "unknown",
               "torch": torch.__version__, "poses": res}, open(out_path, "w"))


if __name__ == "__main__":
    if len(sys.argv) != 4:
        print(__doc__, file=sys.stderr)
        sys.exit(2)
    main(*sys.argv[1:])
