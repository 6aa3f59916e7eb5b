//! HPoser: rotations, gradient flow, training that learns, exact checkpoints and resumes.

use std::process::Command;

use hposer::Hposer;
use hposer::rotation::{matrix_to_axis_angle, rot6d_to_matrix};
use hposer::train::{TrainSpec, load, read_sidecar, train};
use mano::{HandLayer, open_hand};
use tch::{Device, Kind, Tensor};
use tpgp_config::HposerConfig;

fn corpus(n: usize, seed: i64) -> Tensor {
    hposer::corpus::anatomical(open_hand(), n, seed as u64)
}

/// libtorch's random generator is global to the process: tests that seed it and draw
/// from it must not interleave.
static RNG: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn rng() -> std::sync::MutexGuard<'static, ()> {
    RNG.lock().unwrap_or_else(|e| e.into_inner())
}

fn cfg() -> HposerConfig {
    // The paper's architecture and loss, narrower and faster for a test.
    HposerConfig {
        hidden: 128,
        lr: 1e-3,
        epochs: 3,
        extra_terms_until_epoch: Some(1),
        min_steps: 0,
        ..HposerConfig::default()
    }
}

#[test]
fn rotations_round_trip() {
    let _rng = rng();
    tch::manual_seed(1);
    // Below half a turn (|aa| ≤ 2.6 rad), where axis-angle is unique.
    let aa = (Tensor::rand([500, 3], (Kind::Double, Device::Cpu)) - 0.5) * 3.0;
    let r = mano::layer::rodrigues(&aa);
    let back = matrix_to_axis_angle(&r);
    assert!(f64::try_from((&back - &aa).abs().max()).unwrap() < 1e-6);
    let m = rot6d_to_matrix(&Tensor::randn([100, 6], (Kind::Double, Device::Cpu)));
    let eye = m.transpose(-1, -2).matmul(&m) - Tensor::eye(3, (Kind::Double, Device::Cpu));
    assert!(f64::try_from(eye.abs().max()).unwrap() < 1e-6);
    assert!(f64::try_from((m.det() - 1.0).abs().max()).unwrap() < 1e-6);
}

#[test]
fn gradients_flow_from_the_decoded_pose_to_the_latent_code() {
    let _rng = rng();
    tch::manual_seed(2);
    let m = Hposer::new(5, 64, 0.1, tpgp_config::Activation::LeakyRelu, Device::Cpu);
    let z = Tensor::randn([4, 5], (Kind::Float, Device::Cpu)).set_requires_grad(true);
    let theta = m.decode(&z, false);
    assert_eq!(theta.size(), vec![4, 45]);
    theta.square().sum(Kind::Float).backward();
    let g = z.grad();
    assert!(bool::try_from(g.isfinite().all()).unwrap());
    assert!(f64::try_from(g.abs().sum(Kind::Float)).unwrap() > 0.0);
}

#[test]
fn training_learns_and_checkpoints_reload_exactly() {
    let _rng = rng();
    let layer = HandLayer::new(open_hand(), Device::Cpu, Kind::Float, true).unwrap();
    let data = corpus(1200, 3);
    let dir = tempfile::tempdir().unwrap();
    let c = cfg();
    let spec = TrainSpec {
        cfg: &c,
        seed: 7,
        corpus: &data,
        held_out: None,
        data: "test corpus".into(),
        out_dir: dir.path().into(),
        stop_after: None,
        joints: None,
    };
    let (model, side) = train(&spec, &layer, |_, _, _, _| {}).unwrap();
    let errs: Vec<f64> = side.stats.iter().map(|s| s.val_vertex_mm).collect();
    println!("held-out reconstruction error per epoch (mm): {errs:?}");
    assert_eq!(side.epochs_done, 3);
    assert!(errs[2] < errs[0], "{errs:?}");
    assert!(errs[2] < 15.0, "{errs:?}");
    let (back, side2) = load(dir.path(), Device::Cpu).unwrap();
    assert_eq!(side2, side);
    let probe = corpus(16, 99);
    assert!(
        model.reconstruct(&probe).equal(&back.reconstruct(&probe)),
        "reloaded model differs"
    );

    // A damaged sidecar that asks for an absurd network is refused before anything is
    // built (it was an allocation panic: 540 GB for hidden = 3e9).
    let side_path = dir.path().join("hposer.json");
    let good = std::fs::read_to_string(&side_path).unwrap();
    for (edit, expect) in [
        (
            ("\"hidden\": 128", "\"hidden\": 3000000000"),
            "`hposer.hidden` must be in 1..=8192, got 3000000000",
        ),
        (
            ("\"dim_z\": ", "\"dim_z\": 9"),
            "`hposer.dim_z` must be in 1..=45 (θp has 45 values), got 9",
        ),
        (
            ("\"dropout\": ", "\"dropout\": 7"),
            "`hposer.dropout` must be in [0, 1), got 7",
        ),
        (
            ("\"hidden\": 128", "\"hidden\": -128"),
            "`hidden` is -128, not a size",
        ),
    ] {
        assert!(good.contains(edit.0), "{good}");
        std::fs::write(&side_path, good.replacen(edit.0, edit.1, 1)).unwrap();
        let e = load(dir.path(), Device::Cpu)
            .map(|_| ())
            .unwrap_err()
            .to_string();
        assert!(e.contains("hposer.json") && e.contains(expect), "{e}");
    }
    std::fs::write(&side_path, &good).unwrap();

    // The weights file is standard safetensors: parse it with plain Python + numpy.
    let py = std::env::var("TPGP_PYTHON").unwrap_or_else(|_| "python3".into());
    let have = Command::new(&py)
        .args(["-c", "import numpy"])
        .status()
        .is_ok_and(|s| s.success());
    if !have {
        assert!(
            std::env::var("TPGP_REQUIRE_PYTHON_CHECKS").is_err(),
            "numpy is required here"
        );
        return;
    }
    let code = format!(
        "import json, struct, numpy as np\nb = open({:?}, 'rb').read()\nn = struct.unpack('<Q', b[:8])[0]\nh = json.loads(b[8:8+n])\n\
         t = h['decoder.out.weight']; a = np.frombuffer(b[8+n+t['data_offsets'][0]:8+n+t['data_offsets'][1]], dtype=np.float32).reshape(t['shape'])\n\
         print(t['dtype'], a.shape, repr(float(a.sum())))",
        dir.path().join("hposer.safetensors").display().to_string()
    );
    let out = Command::new(&py).args(["-c", &code]).output().unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let w = model
        .named_tensors()
        .into_iter()
        .find(|(n, _)| n == "decoder.out.weight")
        .unwrap()
        .1;
    let sum = f64::try_from(w.sum(Kind::Double)).unwrap();
    let parts: Vec<&str> = text.split_whitespace().collect();
    assert_eq!(parts[0], "F32");
    assert!(text.contains("(90, 128)"), "{text}");
    assert!(
        (parts.last().unwrap().parse::<f64>().unwrap() - sum).abs() < 1e-3,
        "{text} vs {sum}"
    );
}

#[test]
fn an_interrupted_run_resumes_to_the_same_weights() {
    let _rng = rng();
    let layer = HandLayer::new(open_hand(), Device::Cpu, Kind::Float, true).unwrap();
    let data = corpus(600, 4);
    let c = HposerConfig { epochs: 2, ..cfg() };
    let (a, b) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let straight = TrainSpec {
        cfg: &c,
        seed: 11,
        corpus: &data,
        held_out: None,
        data: "t".into(),
        out_dir: a.path().into(),
        stop_after: None,
        joints: None,
    };
    let (ma, _) = train(&straight, &layer, |_, _, _, _| {}).unwrap();
    let c2 = tempfile::tempdir().unwrap();
    let again = TrainSpec {
        out_dir: c2.path().into(),
        ..TrainSpec {
            cfg: &c,
            seed: 11,
            corpus: &data,
            held_out: None,
            data: "t".into(),
            out_dir: a.path().into(),
            stop_after: None,
            joints: None,
        }
    };
    let (mc, _) = train(&again, &layer, |_, _, _, _| {}).unwrap();
    for ((na, ta), (_, tc)) in ma.named_tensors().iter().zip(mc.named_tensors().iter()) {
        assert!(ta.equal(tc), "{na} differs between two identical runs");
    }
    let first = TrainSpec {
        out_dir: b.path().into(),
        stop_after: Some(1),
        joints: None,
        ..straight
    };
    let (_, s1) = train(&first, &layer, |_, _, _, _| {}).unwrap();
    assert_eq!(s1.epochs_done, 1);
    let sidecar_after_one = std::fs::read(b.path().join("hposer.json")).unwrap();
    let rest = TrainSpec {
        stop_after: None,
        joints: None,
        ..first
    };
    // Resuming into that folder with another corpus is refused, naming both.
    let other = corpus(600, 5);
    let wrong = TrainSpec {
        corpus: &other,
        data: "another".into(),
        out_dir: b.path().into(),
        stop_after: None,
        joints: None,
        ..straight
    };
    let e = train(&wrong, &layer, |_, _, _, _| {})
        .err()
        .unwrap()
        .to_string();
    assert!(
        e.contains("another corpus") && e.contains("hposer.json") && e.contains("another"),
        "{e}"
    );
    let (mb, s2) = train(&rest, &layer, |_, _, _, _| {}).unwrap();
    assert_eq!(s2.epochs_done, 2);
    assert_eq!(s2.corpus_fnv, s1.corpus_fnv);
    assert!(s2.corpus_fnv.is_some());
    for ((na, ta), (nb, tb)) in ma.named_tensors().iter().zip(mb.named_tensors().iter()) {
        assert_eq!(na, nb);
        assert!(ta.equal(tb), "{na} differs after resuming");
    }
    // Killed after the second epoch's weights were written but before its sidecar: the
    // sidecar says one epoch. The resumed run goes on from the weights' own record (two
    // epochs, nothing left), repairs the sidecar and ends as the uninterrupted run did.
    std::fs::write(b.path().join("hposer.json"), &sidecar_after_one).unwrap();
    assert_eq!(read_sidecar(b.path()).unwrap().epochs_done, 1);
    let (mc, s3) = train(&rest, &layer, |_, _, _, _| {}).unwrap();
    assert_eq!(s3.epochs_done, 2);
    assert_eq!(s3.stats, s2.stats);
    assert_eq!(read_sidecar(b.path()).unwrap().stats, s2.stats);
    for ((na, ta), (_, tc)) in ma.named_tensors().iter().zip(mc.named_tensors().iter()) {
        assert!(
            ta.equal(tc),
            "{na} differs after a kill between the two writes"
        );
    }
    // A checkpoint without that record (as written before it existed) still loads for
    // use, but resuming its training is an error naming the file.
    let w = b.path().join("hposer.safetensors");
    let kept: Vec<(String, Tensor)> = Tensor::read_safetensors(&w)
        .unwrap()
        .into_iter()
        .filter(|(n, _)| n != "checkpoint.stats")
        .collect();
    let refs: Vec<(&str, &Tensor)> = kept.iter().map(|(n, t)| (n.as_str(), t)).collect();
    tensors::save(&w, &refs).unwrap();
    let (md, _) = load(b.path(), Device::Cpu).unwrap();
    for ((na, ta), (_, td)) in ma.named_tensors().iter().zip(md.named_tensors().iter()) {
        assert!(ta.equal(td), "{na} differs after loading");
    }
    let e = train(&rest, &layer, |_, _, _, _| {})
        .err()
        .unwrap()
        .to_string();
    assert!(
        e.contains("checkpoint.stats") && e.contains("hposer.safetensors"),
        "{e}"
    );
}

#[test]
fn held_out_poses_are_what_training_validates_on_and_the_activation_is_kept() {
    let _rng = rng();
    let layer = HandLayer::new(open_hand(), Device::Cpu, Kind::Float, true).unwrap();
    let (data, held) = (corpus(600, 21), corpus(80, 22));
    let c = HposerConfig {
        epochs: 2,
        min_steps: 1,
        activation: tpgp_config::Activation::Silu,
        ..cfg()
    };
    let dir = tempfile::tempdir().unwrap();
    let spec = TrainSpec {
        cfg: &c,
        seed: 3,
        corpus: &data,
        held_out: Some(&held),
        data: "t".into(),
        out_dir: dir.path().into(),
        stop_after: None,
        joints: None,
    };
    let (model, side) = train(&spec, &layer, |_, _, _, _| {}).unwrap();
    assert_eq!(side.activation, tpgp_config::Activation::Silu);
    // The whole corpus is trained on: 600 / 128 = 4 batches an epoch, 2 epochs.
    assert_eq!(side.epochs_planned, 2);
    let last = side.stats.last().unwrap().val_vertex_mm;
    let direct = hposer::train::reconstruction_mm(&model, &layer, &held).unwrap();
    assert!((last - direct).abs() < 1e-9, "{last} vs {direct}");
    let (back, _) = load(dir.path(), Device::Cpu).unwrap();
    assert!(model.reconstruct(&held).equal(&back.reconstruct(&held)));
    // The same weights read as LeakyReLU decode differently: the sidecar's activation
    // is what makes the reload exact. A sidecar written before it existed reads as
    // LeakyReLU, what every earlier checkpoint used.
    let p = dir.path().join(hposer::train::SIDECAR);
    let mut json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&p).unwrap()).unwrap();
    json.as_object_mut().unwrap().remove("activation");
    std::fs::write(&p, json.to_string()).unwrap();
    let (old, side) = load(dir.path(), Device::Cpu).unwrap();
    assert_eq!(side.activation, tpgp_config::Activation::LeakyRelu);
    assert!(!old.reconstruct(&held).equal(&model.reconstruct(&held)));
    // Held-out poses of the wrong shape are refused.
    let bad = Tensor::zeros([5, 44], (Kind::Float, Device::Cpu));
    let other = tempfile::tempdir().unwrap();
    let e = train(
        &TrainSpec {
            held_out: Some(&bad),
            out_dir: other.path().into(),
            ..spec
        },
        &layer,
        |_, _, _, _| {},
    )
    .err()
    .unwrap()
    .to_string();
    assert!(e.contains("held-out"), "{e}");
}
