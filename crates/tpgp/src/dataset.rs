//! `--dataset NAME`: the default files of each benchmark, in one place.

use std::path::PathBuf;

use anyhow::bail;

/// Where a dataset's benchmark, HPoser checkpoint and hand model live by default.
pub struct Defaults {
    pub benchmark: PathBuf,
    pub hposer: PathBuf,
    /// The trained refiners' folder (RefineNet's checkpoint; data/refiners/{dataset}).
    pub refiners: PathBuf,
    pub model: String,
    /// The command that makes the benchmark when it is missing (`None`: made on the fly).
    pub make: Option<&'static str>,
}

pub const NAMES: &str = "synthetic, ycb, grab or contactpose";

pub fn defaults(dataset: &str) -> anyhow::Result<Defaults> {
    let mano = "data/models/mano_right.h5".to_owned();
    Ok(match dataset {
        "synthetic" => Defaults {
            benchmark: "data/synthetic.h5".into(),
            hposer: "data/hposer/dz5".into(),
            refiners: "data/refiners/synthetic".into(),
            model: "open".into(),
            make: None,
        },
        "ycb" => Defaults {
            benchmark: "data/ycb.h5".into(),
            // Its own corpus's prior: sharing data/hposer/dz5 with the synthetic set let
            // whichever ran first train the other's checkpoint.
            hposer: "data/hposer/ycb-dz5".into(),
            refiners: "data/refiners/ycb".into(),
            model: "open".into(),
            make: Some("cargo xtask data synth --objects PATH/TO/ycb --out data/ycb.h5"),
        },
        "grab" => Defaults {
            benchmark: "data/grab.h5".into(),
            hposer: "data/hposer/grab-dz5".into(),
            refiners: "data/refiners/grab".into(),
            model: mano,
            make: Some(
                "cargo xtask prepare-grab --grab-dir PATH/TO/grab --mano PATH/TO/MANO_RIGHT.pkl",
            ),
        },
        "contactpose" => Defaults {
            benchmark: "data/contactpose.h5".into(),
            hposer: "data/hposer/contactpose-dz5".into(),
            refiners: "data/refiners/contactpose".into(),
            model: mano,
            make: Some(
                "cargo xtask prepare-contactpose --dir PATH/TO/contactpose_data --mano PATH/TO/MANO_RIGHT.pkl",
            ),
        },
        other => bail!("unknown --dataset {other:?}: {NAMES}"),
    })
}
