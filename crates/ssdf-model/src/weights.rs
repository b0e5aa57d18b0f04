//! Network weights ↔ safetensors, PyTorch `nn.Linear` names and layout: `trunk.{0..3}.weight`
//! `[out, in]`, `trunk.{i}.bias`, `mean.weight`, `mean.bias`, `std.weight`, `std.bias`, f32.

use std::collections::HashMap;
use std::path::Path;

use safetensors::{Dtype, SafeTensors};

use crate::mlp::{input_dim, Linear, StochasticSdfNet, DEPTH, HIDDEN};
use crate::ModelError;

fn names(depth: usize) -> Vec<String> {
    let mut n: Vec<String> = (0..depth).map(|i| format!("trunk.{i}")).collect();
    n.push("mean".into());
    n.push("std".into());
    n
}

/// Serialises named f32 tensors (`name → (shape, values)`) to safetensors bytes.
pub fn to_safetensors(tensors: &[(String, Vec<usize>, &[f32])]) -> Result<Vec<u8>, ModelError> {
    let bytes: Vec<(String, Vec<usize>, Vec<u8>)> = tensors
        .iter()
        .map(|(n, s, v)| (n.clone(), s.clone(), v.iter().flat_map(|x| x.to_le_bytes()).collect()))
        .collect();
    let views = bytes
        .iter()
        .map(|(n, s, b)| {
            let v = safetensors::tensor::TensorView::new(Dtype::F32, s.clone(), b).expect("shape matches data");
            (n.clone(), v)
        })
        .collect::<Vec<_>>();
    safetensors::serialize(views, None::<HashMap<String, String>>)
        .map_err(|e| ModelError::Format { path: "<weights>".into(), message: e.to_string() })
}

/// Reads one f32 tensor of the expected shape.
pub fn read_tensor(st: &SafeTensors<'_>, name: &str, shape: &[usize], path: &str) -> Result<Vec<f32>, ModelError> {
    let fmt = |message: String| ModelError::Format { path: path.to_string(), message };
    let t = st.tensor(name).map_err(|_| fmt(format!("tensor '{name}' is missing")))?;
    if t.dtype() != Dtype::F32 {
        return Err(fmt(format!("tensor '{name}' has dtype {:?}, expected F32", t.dtype())));
    }
    if t.shape() != shape {
        return Err(fmt(format!("tensor '{name}' has shape {:?}, expected {shape:?}", t.shape())));
    }
    Ok(t.data().chunks_exact(4).map(|c| f32::from_le_bytes(c.try_into().expect("4 bytes"))).collect())
}

impl StochasticSdfNet {
    /// The network's tensors with their PyTorch names and shapes.
    pub fn named_tensors(&self) -> Vec<(String, Vec<usize>, &[f32])> {
        let mut out = Vec::new();
        for (name, l) in names(DEPTH).into_iter().zip(self.layers()) {
            out.push((format!("{name}.weight"), vec![l.n_out, l.n_in], &l.weight[..]));
            out.push((format!("{name}.bias"), vec![l.n_out], &l.bias[..]));
        }
        out
    }

    /// Writes the weights as safetensors (atomically: temporary file, then rename).
    pub fn save(&self, path: &Path) -> Result<(), ModelError> {
        let bytes = to_safetensors(&self.named_tensors())?;
        write_atomic(path, &bytes)
    }

    /// Loads weights for a network with `n_q` joints and `n_links` links; every tensor's
    /// presence, dtype and shape is checked.
    pub fn load(path: &Path, n_q: usize, n_links: usize) -> Result<Self, ModelError> {
        let p = path.display().to_string();
        let bytes = std::fs::read(path).map_err(|source| ModelError::Io { path: p.clone(), source })?;
        let st = SafeTensors::deserialize(&bytes).map_err(|e| ModelError::Format {
            path: p.clone(),
            message: format!("not a valid safetensors file: {e}"),
        })?;
        let mut layers = Vec::new();
        let mut n_in = input_dim(n_q);
        for (i, name) in names(DEPTH).iter().enumerate() {
            let n_out = if i < DEPTH { HIDDEN } else { n_links };
            let l_in = if i < DEPTH { n_in } else { HIDDEN };
            let weight = read_tensor(&st, &format!("{name}.weight"), &[n_out, l_in], &p)?;
            let bias = read_tensor(&st, &format!("{name}.bias"), &[n_out], &p)?;
            layers.push(Linear { n_in: l_in, n_out, weight, bias });
            if i < DEPTH {
                n_in = HIDDEN;
            }
        }
        let std = layers.pop().expect("std layer");
        let mean = layers.pop().expect("mean layer");
        Ok(Self { n_q, n_links, trunk: layers, mean, std })
    }
}

/// Writes `bytes` to `path` via a temporary file in the same folder, so a crash or error never
/// leaves a partial file under the final name.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), ModelError> {
    let io = |source| ModelError::Io { path: path.display().to_string(), source };
    let tmp = path.with_extension("partial");
    std::fs::write(&tmp, bytes).map_err(io)?;
    std::fs::rename(&tmp, path).map_err(io)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn round_trip_and_shape_errors() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
        let net = StochasticSdfNet::new(8, 11, 0.02, &mut rng);
        let dir = std::env::temp_dir().join(format!("ssdf-w-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("model.safetensors");
        net.save(&p).unwrap();
        let back = StochasticSdfNet::load(&p, 8, 11).unwrap();
        for (a, b) in net.layers().iter().zip(back.layers()) {
            assert_eq!(a.weight, b.weight);
            assert_eq!(a.bias, b.bias);
        }
        let e = StochasticSdfNet::load(&p, 7, 11).unwrap_err().to_string();
        assert!(e.contains("trunk.0.weight") && e.contains("shape"), "{e}");
        let e = StochasticSdfNet::load(&p, 8, 12).unwrap_err().to_string();
        assert!(e.contains("mean.weight"), "{e}");
        let bytes = std::fs::read(&p).unwrap();
        std::fs::write(&p, &bytes[..bytes.len() / 2]).unwrap();
        assert!(StochasticSdfNet::load(&p, 8, 11).unwrap_err().to_string().contains("safetensors"));
        std::fs::remove_dir_all(&dir).ok();
    }
}
