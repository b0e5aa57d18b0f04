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
    let values: Vec<f32> =
        t.data().chunks_exact(4).map(|c| f32::from_le_bytes(c.try_into().expect("4 bytes"))).collect();
    if let Some(i) = values.iter().position(|v| !v.is_finite()) {
        return Err(fmt(format!("tensor '{name}' holds a non-finite value ({}) at index {i}", values[i])));
    }
    Ok(values)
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

    /// Writes the weights as safetensors (atomically: temporary file, then rename); returns
    /// the written bytes' `bytes_fnv64`.
    pub fn save(&self, path: &Path) -> Result<String, ModelError> {
        let bytes = to_safetensors(&self.named_tensors())?;
        write_atomic(path, &bytes)?;
        Ok(bytes_fnv64(&bytes))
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
    use std::sync::atomic::{AtomicU64, Ordering};
    static NEXT: AtomicU64 = AtomicU64::new(0);
    let io = |source| ModelError::Io { path: path.display().to_string(), source };
    if path.is_dir() {
        return Err(io(std::io::Error::new(std::io::ErrorKind::IsADirectory, "is a folder, not a file")));
    }
    // One temporary name per writer (process and call): concurrent writers of one file never
    // share it; the last rename wins whole.
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let tmp =
        path.with_file_name(format!(".{name}.{}.{}.partial", std::process::id(), NEXT.fetch_add(1, Ordering::Relaxed)));
    let result = std::fs::write(&tmp, bytes).and_then(|()| std::fs::rename(&tmp, path));
    if result.is_err() {
        // Disk full, permissions: leave no temporary file behind.
        let _ = std::fs::remove_file(&tmp);
    }
    result.map_err(io)
}

/// FNV-1a 64-bit hash of a model folder's `model.safetensors` (16 hex digits): which weights a
/// path was planned with (`ssdf plan` records it in the path file).
pub fn weights_fnv64(dir: &Path) -> Result<String, ModelError> {
    file_fnv64(&dir.join("model.safetensors"))
}

/// FNV-1a 64-bit hash of a file's bytes (16 hex digits).
pub fn file_fnv64(path: &Path) -> Result<String, ModelError> {
    let bytes = std::fs::read(path).map_err(|source| ModelError::Io { path: path.display().to_string(), source })?;
    Ok(bytes_fnv64(&bytes))
}

/// FNV-1a 64-bit hash of `bytes` (16 hex digits).
pub fn bytes_fnv64(bytes: &[u8]) -> String {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in bytes {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    format!("{h:016x}")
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
        // No temporary file is left beside it; a folder given as the file is refused.
        let left: Vec<_> = std::fs::read_dir(&dir).unwrap().filter_map(|e| e.ok()).map(|e| e.file_name()).collect();
        assert_eq!(left.len(), 1, "{left:?}");
        assert!(write_atomic(&dir, b"x").unwrap_err().to_string().contains("folder"));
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
