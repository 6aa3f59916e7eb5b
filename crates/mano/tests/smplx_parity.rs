//! Parity with smplx's MANO layer (the reference Python implementation) on the open
//! hand's MANO-format pickle. Needs torch and smplx in Python: `cargo xtask parity`
//! installs them (≈ 4.7 GB with CUDA libraries, so not part of `cargo xtask test`) and
//! sets TPGP_REQUIRE_SMPLX=1 so this runs instead of skipping. Measured on the
//! development machine: max vertex error 1.1e-8 m, max joint error 3.6e-9 m.

use std::path::Path;
use std::process::Command;

use mano::{HandLayer, HandParams, file, open_hand};
use tch::{Device, Kind, Tensor};

#[test]
fn open_hand_matches_smplx_mano_to_a_hundredth_of_a_millimetre() {
    let py = std::env::var("TPGP_PYTHON").unwrap_or_else(|_| "python3".into());
    let have = Command::new(&py)
        .args(["-c", "import smplx, torch, h5py"])
        .status()
        .is_ok_and(|s| s.success());
    if !have {
        assert!(
            std::env::var("TPGP_REQUIRE_SMPLX").is_err(),
            "TPGP_REQUIRE_SMPLX is set but smplx/torch/h5py cannot be imported"
        );
        eprintln!("skipped: smplx/torch not installed (run `cargo xtask parity`)");
        return;
    }
    let scripts = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scripts");
    let dir = tempfile::tempdir().unwrap();
    let (h5, pkl) = (dir.path().join("open.h5"), dir.path().join("open.pkl"));
    file::save(open_hand(), &h5).unwrap();
    let st = Command::new(&py)
        .arg(scripts.join("mano_pkl.py"))
        .args(["export".as_ref(), h5.as_os_str(), pkl.as_os_str()])
        .status()
        .unwrap();
    assert!(st.success());

    tch::manual_seed(2024);
    let o = (Kind::Double, Device::Cpu);
    let n = 16;
    let tr = Tensor::randn([n, 3], o) * 0.1;
    let go = Tensor::randn([n, 3], o);
    let hp = Tensor::randn([n, 45], o) * 0.6;
    let betas = Tensor::randn([n, 10], o);
    let rows = |t: &Tensor| -> Vec<Vec<f64>> {
        let v: Vec<f64> = Vec::try_from(t.flatten(0, -1)).unwrap();
        v.chunks(t.size()[1] as usize)
            .map(<[f64]>::to_vec)
            .collect()
    };
    let poses: Vec<serde_json::Value> = (0..n as usize)
        .map(|i| {
            serde_json::json!({"transl": rows(&tr)[i], "global_orient": rows(&go)[i],
                               "hand_pose": rows(&hp)[i], "betas": rows(&betas)[i]})
        })
        .collect();
    let poses_path = dir.path().join("poses.json");
    std::fs::write(&poses_path, serde_json::to_string(&poses).unwrap()).unwrap();
    let out_path = dir.path().join("smplx.json");
    let out = Command::new(&py)
        .arg(scripts.join("smplx_parity.py"))
        .args([
            pkl.as_os_str(),
            poses_path.as_os_str(),
            out_path.as_os_str(),
        ])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let reference: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&out_path).unwrap()).unwrap();

    let layer = HandLayer::new(open_hand(), Device::Cpu, Kind::Double, true).unwrap();
    let ours = layer
        .forward(&HandParams {
            transl: &tr,
            global_orient: &go,
            hand_pose: &hp,
            betas: Some(&betas),
        })
        .unwrap();
    let flat = |t: &Tensor| Vec::<f64>::try_from(t.flatten(0, -1)).unwrap();
    let (ov, oj) = (flat(&ours.vertices), flat(&ours.joints));
    let flatten_json = |key: &str| -> Vec<f64> {
        reference["poses"]
            .as_array()
            .unwrap()
            .iter()
            .flat_map(|p| {
                p[key]
                    .as_array()
                    .unwrap()
                    .iter()
                    .flat_map(|r| r.as_array().unwrap().iter().map(|x| x.as_f64().unwrap()))
                    .collect::<Vec<_>>()
            })
            .collect()
    };
    let (rv, rj) = (flatten_json("vertices"), flatten_json("joints"));
    assert_eq!((ov.len(), oj.len()), (rv.len(), rj.len()));
    let err = |a: &[f64], b: &[f64]| {
        a.iter()
            .zip(b)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f64::max)
    };
    let (ev, ej) = (err(&ov, &rv), err(&oj, &rj));
    println!(
        "smplx parity ({} poses, torch {}): max vertex error {ev:.2e} m, max joint error {ej:.2e} m",
        n, reference["torch"]
    );
    assert!(ev <= 1e-5 && ej <= 1e-5, "vertices {ev} m, joints {ej} m");
}
