//! Proves the libtorch that xtask installed works: autograd, an optimiser, files.

use tch::nn::OptimizerConfig;
use tch::{Device, Kind, Tensor, nn};
use tensors::{Expect, TensorError};

#[test]
fn autograd_matches_the_analytic_derivative() {
    // d/dx (x³ + 2x) = 3x² + 2
    let x = Tensor::from_slice(&[-1.5f64, 0.0, 0.5, 2.0]).set_requires_grad(true);
    let y = (x.pow_tensor_scalar(3) + &x * 2.0).sum(Kind::Double);
    y.backward();
    let g: Vec<f64> = Vec::try_from(x.grad()).unwrap();
    for (xi, gi) in [-1.5f64, 0.0, 0.5, 2.0].iter().zip(g) {
        assert!((gi - (3.0 * xi * xi + 2.0)).abs() < 1e-12, "x={xi}: {gi}");
    }
}

#[test]
fn adam_finds_the_least_squares_solution() {
    // min ‖A w − b‖² has the closed form w* = (AᵀA)⁻¹Aᵀb; Adam must get there.
    let a = Tensor::from_slice(&[
        1.0f32, 2.0, 0.5, -1.0, 3.0, 1.0, -2.0, 0.5, 1.5, 1.0, 0.0, 2.0,
    ])
    .reshape([4, 3]);
    let b = Tensor::from_slice(&[1.0f32, -2.0, 0.5, 3.0]);
    let exact = a.pinverse(1e-10).matmul(&b);

    let vs = nn::VarStore::new(Device::Cpu);
    let w = vs.root().zeros("w", &[3]);
    let mut opt = nn::Adam::default().build(&vs, 5e-2).unwrap();
    for _ in 0..3000 {
        let loss = (a.matmul(&w) - &b).square().sum(Kind::Float);
        opt.backward_step(&loss);
    }
    let err = f64::try_from((&w - &exact).abs().max()).unwrap();
    assert!(
        err < 1e-3,
        "Adam ended {err} from the least-squares solution"
    );
}

#[test]
fn safetensors_round_trip_is_exact_and_checked() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("w.safetensors");
    tch::manual_seed(7);
    let w = Tensor::randn([5, 3], (Kind::Float, Device::Cpu));
    let b = Tensor::randn([3], (Kind::Float, Device::Cpu));
    tensors::save(&path, &[("layer.weight", &w), ("layer.bias", &b)]).unwrap();

    let back = tensors::load(
        &path,
        &[
            Expect {
                name: "layer.weight",
                shape: &[5, 3],
            },
            Expect {
                name: "layer.bias",
                shape: &[-1],
            },
        ],
        Device::Cpu,
    )
    .unwrap();
    assert!(back[0].equal(&w) && back[1].equal(&b));

    let missing = tensors::load(
        &path,
        &[Expect {
            name: "nope",
            shape: &[3],
        }],
        Device::Cpu,
    );
    match missing {
        Err(TensorError::Missing { name, have, .. }) => {
            assert_eq!(name, "nope");
            assert_eq!(have, "layer.bias, layer.weight");
        }
        other => panic!("expected Missing, got {other:?}"),
    }
    let shape = tensors::load(
        &path,
        &[Expect {
            name: "layer.weight",
            shape: &[3, 5],
        }],
        Device::Cpu,
    );
    assert!(matches!(shape, Err(TensorError::Shape { .. })), "{shape:?}");

    // A truncated file is an error naming the file, not a panic.
    let bytes = std::fs::read(&path).unwrap();
    let cut = dir.path().join("cut.safetensors");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    let e = tensors::load(
        &cut,
        &[Expect {
            name: "layer.bias",
            shape: &[3],
        }],
        Device::Cpu,
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("cut.safetensors"), "{e}");
}

#[test]
fn nan_in_a_checkpoint_is_reported() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("nan.safetensors");
    let t = Tensor::from_slice(&[1.0f32, f32::NAN]);
    tensors::save(&path, &[("x", &t)]).unwrap();
    let r = tensors::load(
        &path,
        &[Expect {
            name: "x",
            shape: &[2],
        }],
        Device::Cpu,
    );
    assert!(matches!(r, Err(TensorError::NonFinite { .. })), "{r:?}");
}

#[test]
fn devices_parse_and_cuda_is_checked() {
    assert_eq!(tensors::parse_device("cpu").unwrap(), Device::Cpu);
    assert!(matches!(
        tensors::parse_device("gpu"),
        Err(TensorError::BadDevice(_))
    ));
    assert!(matches!(
        tensors::parse_device("cuda:x"),
        Err(TensorError::BadDevice(_))
    ));
    let cuda = tensors::parse_device("cuda");
    if tch::Cuda::is_available() {
        assert_eq!(cuda.unwrap(), Device::Cuda(0));
    } else {
        assert!(matches!(cuda, Err(TensorError::NoCuda { .. })), "{cuda:?}");
    }
}

#[test]
fn every_changed_byte_of_a_checkpoint_is_an_error_naming_it() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("c.safetensors");
    let t = Tensor::from_slice(&[1.0f32, -2.5, 3.25, 0.0]).view([2, 2]);
    tensors::save(&path, &[("w", &t)]).unwrap();
    let expect = [Expect {
        name: "w",
        shape: &[2, 2],
    }];
    let good = std::fs::read(&path).unwrap();
    // Still plain safetensors: libtorch's reader sees the tensor and the 8-byte-aligned
    // header, our checksum inside its `__metadata__`.
    let n = u64::from_le_bytes(good[..8].try_into().unwrap()) as usize;
    assert_eq!(n % 8, 0);
    assert!(
        std::str::from_utf8(&good[8..8 + n])
            .unwrap()
            .contains("__metadata__")
    );
    let read = Tensor::read_safetensors(&path).unwrap();
    assert!(read[0].1.equal(&t));
    assert!(tensors::load(&path, &expect, Device::Cpu).unwrap()[0].equal(&t));
    let mut rng = util::SplitMix(5);
    for at in 0..good.len() {
        let mut bad = good.clone();
        bad[at] ^= 1 + (rng.next_u64() % 255) as u8;
        std::fs::write(&path, &bad).unwrap();
        let e = match tensors::load(&path, &expect, Device::Cpu) {
            Err(e) => e.to_string(),
            Ok(_) => panic!("byte {at} of {} changed, accepted", good.len()),
        };
        assert!(e.contains("c.safetensors"), "{e}");
    }
    // A file another program wrote (here libtorch alone) carries no checksum: refused.
    Tensor::write_safetensors(&[("w", &t)], &path).unwrap();
    let e = tensors::load(&path, &expect, Device::Cpu)
        .unwrap_err()
        .to_string();
    assert!(e.contains("no tpgp-rs checksum"), "{e}");
}
