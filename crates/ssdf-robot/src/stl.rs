//! A small STL reader (binary and ASCII): vertices only, as needed for convex hulls.

use std::path::Path;

use nalgebra::Point3;

use crate::RobotError;

/// Reads all triangle vertices of an STL file (binary or ASCII).
pub(crate) fn read_stl_vertices(path: &Path) -> Result<Vec<Point3<f64>>, RobotError> {
    let bytes = std::fs::read(path).map_err(|source| RobotError::Io { path: path.to_path_buf(), source })?;
    parse_stl(&bytes).map_err(|message| RobotError::Mesh { path: path.display().to_string(), message })
}

/// Parses STL bytes. Binary if the size matches the triangle count in the header, else ASCII.
pub(crate) fn parse_stl(bytes: &[u8]) -> Result<Vec<Point3<f64>>, String> {
    if bytes.len() >= 84 {
        let n = u32::from_le_bytes([bytes[80], bytes[81], bytes[82], bytes[83]]) as usize;
        if n.checked_mul(50).and_then(|m| m.checked_add(84)) == Some(bytes.len()) {
            let mut out = Vec::with_capacity(3 * n);
            for t in 0..n {
                let base = 84 + 50 * t + 12; // skip the normal
                for v in 0..3 {
                    let o = base + 12 * v;
                    let f = |k: usize| {
                        f32::from_le_bytes([
                            bytes[o + 4 * k],
                            bytes[o + 4 * k + 1],
                            bytes[o + 4 * k + 2],
                            bytes[o + 4 * k + 3],
                        ]) as f64
                    };
                    out.push(Point3::new(f(0), f(1), f(2)));
                }
            }
            if out.is_empty() {
                return Err("binary STL has no triangles".into());
            }
            return Ok(out);
        }
    }
    let text = std::str::from_utf8(bytes)
        .map_err(|_| "neither a valid binary STL (size does not match the triangle count) nor ASCII STL".to_string())?;
    if !text.trim_start().starts_with("solid") {
        return Err("not an STL file: binary size mismatch and no ASCII 'solid' header".into());
    }
    let mut out = Vec::new();
    for (lineno, line) in text.lines().enumerate() {
        let mut it = line.split_whitespace();
        if it.next() == Some("vertex") {
            let mut xyz = [0.0; 3];
            for v in &mut xyz {
                *v = it
                    .next()
                    .and_then(|s| s.parse::<f64>().ok())
                    .ok_or_else(|| format!("line {}: bad vertex '{}'", lineno + 1, line.trim()))?;
            }
            out.push(Point3::new(xyz[0], xyz[1], xyz[2]));
        }
    }
    if out.is_empty() {
        return Err("ASCII STL has no vertices".into());
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ascii_and_binary_agree() {
        let ascii = "solid t\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 1 0 0\nvertex 0 1 0.5\nendloop\nendfacet\nendsolid t\n";
        let a = parse_stl(ascii.as_bytes()).unwrap();
        let mut bin = vec![0u8; 80];
        bin.extend_from_slice(&1u32.to_le_bytes());
        for f in [0f32, 0., 1., 0., 0., 0., 1., 0., 0., 0., 1., 0.5] {
            bin.extend_from_slice(&f.to_le_bytes());
        }
        bin.extend_from_slice(&[0, 0]);
        let b = parse_stl(&bin).unwrap();
        assert_eq!(a, b);
        assert_eq!(a.len(), 3);
    }

    #[test]
    fn truncated_binary_is_an_error() {
        let mut bin = vec![0u8; 80];
        bin.extend_from_slice(&2u32.to_le_bytes());
        bin.extend_from_slice(&[0u8; 60]);
        assert!(parse_stl(&bin).is_err());
        assert!(parse_stl(b"solid x\nvertex 1 2\n").is_err());
    }
}
