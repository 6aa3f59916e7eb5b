//! A training checkpoint in one safetensors file: the network's variables under their
//! names, each optimiser's moments under `adam.<name>.{m,v,t}`, and the per-epoch
//! statistics as one `[epochs, width]` f64 tensor — so that a run resumed from it
//! continues exactly where the weights are, whatever a sidecar written after them says.

use std::path::Path;

use tch::{Kind, Tensor};

use crate::{Adam, Expect, TensorError};

/// Writes `weights`, the optimisers' states and `stats` (rows of equal width) to `path`
/// atomically ([`crate::save`]).
pub fn save(
    path: &Path,
    weights: &[(String, Tensor)],
    adams: &[(String, Adam)],
    stats_name: &str,
    stats: &[Vec<f64>],
) -> Result<(), TensorError> {
    let mut named: Vec<(String, Tensor)> = weights
        .iter()
        .map(|(n, t)| (n.clone(), t.shallow_clone()))
        .collect();
    for (name, a) in adams {
        named.extend(a.state(&format!("adam.{name}")));
    }
    let width = stats.first().map_or(0, Vec::len);
    let flat: Vec<f64> = stats.iter().flatten().copied().collect();
    named.push((
        stats_name.to_owned(),
        Tensor::from_slice(&flat).view([stats.len() as i64, width as i64]),
    ));
    let refs: Vec<(&str, &Tensor)> = named.iter().map(|(n, t)| (n.as_str(), t)).collect();
    crate::save(path, &refs)
}

/// Copies the checkpoint's weights into `weights` (shapes checked, values finite).
pub fn restore_weights(path: &Path, weights: &[(String, Tensor)]) -> Result<(), TensorError> {
    let shapes: Vec<Vec<i64>> = weights.iter().map(|(_, t)| t.size()).collect();
    let expect: Vec<Expect<'_>> = weights
        .iter()
        .zip(&shapes)
        .map(|((n, _), s)| Expect {
            name: n.as_str(),
            shape: s.as_slice(),
        })
        .collect();
    let device = weights
        .first()
        .map_or(tch::Device::Cpu, |(_, t)| t.device());
    let loaded = crate::load(path, &expect, device)?;
    let _guard = tch::no_grad_guard();
    for ((_, var), val) in weights.iter().zip(loaded) {
        var.shallow_clone().copy_(&val.to_kind(var.kind()));
    }
    Ok(())
}

/// Restores the optimisers' states from a checkpoint [`save`] wrote (after
/// [`restore_weights`] has verified it) and returns its statistics rows, each
/// `width` wide, row e starting with e and a finite training loss.
pub fn restore_state(
    path: &Path,
    adams: &mut [(String, Adam)],
    stats_name: &str,
    width: usize,
) -> Result<Vec<Vec<f64>>, TensorError> {
    let bad = |message: String| TensorError::Read {
        path: path.to_owned(),
        message,
    };
    let all = Tensor::read_safetensors(path).map_err(|e| bad(e.to_string()))?;
    let get = |k: &str| {
        all.iter()
            .find(|(n, _)| n == k)
            .map(|(_, t)| t.shallow_clone())
            .ok_or_else(|| bad(format!("tensor `{k}` is missing")))
    };
    for (name, a) in adams.iter_mut() {
        let (m, v, t) = (
            get(&format!("adam.{name}.m"))?,
            get(&format!("adam.{name}.v"))?,
            get(&format!("adam.{name}.t"))?,
        );
        a.set_state(m, v, t).map_err(bad)?;
    }
    let stats = get(stats_name)?;
    if stats.dim() != 2 || stats.size()[1] != width as i64 || stats.kind() != Kind::Double {
        return Err(bad(format!(
            "`{stats_name}` must be [epochs, {width}] f64, got {:?} {:?}",
            stats.size(),
            stats.kind()
        )));
    }
    let flat = Vec::<f64>::try_from(stats.flatten(0, -1)).map_err(|e| bad(e.to_string()))?;
    let rows: Vec<Vec<f64>> = flat.chunks(width.max(1)).map(<[f64]>::to_vec).collect();
    // Row e must be epoch e's, with a finite loss (its first two values).
    if let Some((e, r)) = rows
        .iter()
        .enumerate()
        .find(|(e, r)| r.first() != Some(&(*e as f64)) || !r.get(1).is_some_and(|l| l.is_finite()))
    {
        return Err(bad(format!(
            "`{stats_name}` row {e} is {r:?}: not epoch {e} with a finite loss"
        )));
    }
    Ok(rows)
}
