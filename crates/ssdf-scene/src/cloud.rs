//! Point clouds as sensed spheres: a depth sensor's cloud (PLY, PCD or XYZ text) becomes the
//! "point-cloud-like set of noisy spheres" the planner sees (§V-B: the sensed obstacles are
//! spheres whose centres are observed with N(0, σ²I₃) noise).
//!
//! [`read_cloud`] reads the points; [`sense_cloud`] moves them into the robot's base frame,
//! crops them, drops the returns of the noise-free obstacles (the table the scene file already
//! models exactly) and of the robot itself, bins the rest into a uniform voxel grid and puts one sphere on each occupied
//! voxel: centred at the centroid of its points, with a radius that reaches every one of them
//! plus a surface margin (the surface between samples). Each sphere therefore covers every
//! point it was made from; its centre is what the sensor observed, and the problem's sensing
//! model says how far the true surface may be from it.

use std::collections::BTreeMap;
use std::path::Path;

use nalgebra::Point3;
use serde::{Deserialize, Serialize};
use ssdf_robot::{LinkPoses, RobotModel};

use crate::error::{field_err, SceneError};
use crate::primitives::{Obstacle, Pose};
use crate::problem::SensedSphere;

/// Point cloud file formats.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CloudFormat {
    /// From the file name's extension: `.ply`, `.pcd`, or `.xyz` / `.txt` / `.csv` / `.pts`.
    Auto,
    /// Stanford PLY: `ascii`, `binary_little_endian` or `binary_big_endian`; the `vertex`
    /// element's `x`, `y`, `z` properties (any numeric type; other properties and elements are
    /// skipped).
    Ply,
    /// PCL's PCD (v0.7): `DATA ascii` or `binary` with fields `x`, `y`, `z` (`binary_compressed`
    /// is refused with a message).
    Pcd,
    /// Text, one point per line: the first three numbers (separated by spaces, tabs or commas)
    /// are x, y, z; further columns are ignored; `#` starts a comment; a first line that is not
    /// numeric is taken as a header.
    Xyz,
}

/// Points read from a cloud file.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Cloud {
    /// Points with three finite coordinates (the file's frame, metres).
    pub points: Vec<[f64; 3]>,
    /// Points skipped because a coordinate was NaN or infinite (PCL's and most depth drivers'
    /// marker of a pixel without a return).
    pub invalid: usize,
}

fn parse_err(context: &str, message: impl Into<String>) -> SceneError {
    SceneError::Parse { path: context.to_string(), message: message.into() }
}

/// Reads a point cloud file (see [`CloudFormat`]).
pub fn read_cloud(path: &Path, format: CloudFormat) -> Result<Cloud, SceneError> {
    let p = path.display().to_string();
    let format = match format {
        CloudFormat::Auto => {
            let ext = path.extension().map(|e| e.to_string_lossy().to_lowercase()).unwrap_or_default();
            match ext.as_str() {
                "ply" => CloudFormat::Ply,
                "pcd" => CloudFormat::Pcd,
                "xyz" | "txt" | "csv" | "pts" => CloudFormat::Xyz,
                _ => {
                    return Err(parse_err(
                        &p,
                        format!(
                            "cannot tell the point cloud format from the extension '{ext}' (known: .ply, .pcd, .xyz, \
                             .txt, .csv, .pts; or name the format)"
                        ),
                    ))
                }
            }
        }
        f => f,
    };
    let bytes = std::fs::read(path).map_err(|source| SceneError::Io { path: p.clone(), source })?;
    parse_cloud(&bytes, format, &p)
}

/// Parses a point cloud from bytes (`format` must not be [`CloudFormat::Auto`]; `context`
/// names the input in errors).
pub fn parse_cloud(bytes: &[u8], format: CloudFormat, context: &str) -> Result<Cloud, SceneError> {
    let mut cloud = Cloud::default();
    let mut push = |x: f64, y: f64, z: f64| {
        if x.is_finite() && y.is_finite() && z.is_finite() {
            cloud.points.push([x, y, z]);
        } else {
            cloud.invalid += 1;
        }
    };
    match format {
        CloudFormat::Auto => return Err(parse_err(context, "the point cloud format must be named")),
        CloudFormat::Ply => parse_ply(bytes, context, &mut push)?,
        CloudFormat::Pcd => parse_pcd(bytes, context, &mut push)?,
        CloudFormat::Xyz => parse_xyz(bytes, context, &mut push)?,
    }
    Ok(cloud)
}

/// A scalar type of PLY / PCD data.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Scalar {
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    I64,
    U64,
    F32,
    F64,
}

impl Scalar {
    fn size(self) -> usize {
        match self {
            Scalar::I8 | Scalar::U8 => 1,
            Scalar::I16 | Scalar::U16 => 2,
            Scalar::I32 | Scalar::U32 | Scalar::F32 => 4,
            Scalar::I64 | Scalar::U64 | Scalar::F64 => 8,
        }
    }

    fn ply(name: &str) -> Option<Self> {
        Some(match name {
            "char" | "int8" => Scalar::I8,
            "uchar" | "uint8" => Scalar::U8,
            "short" | "int16" => Scalar::I16,
            "ushort" | "uint16" => Scalar::U16,
            "int" | "int32" => Scalar::I32,
            "uint" | "uint32" => Scalar::U32,
            "float" | "float32" => Scalar::F32,
            "double" | "float64" => Scalar::F64,
            _ => return None,
        })
    }

    /// Reads one value at the start of `b` (which holds at least `size()` bytes).
    fn read(self, b: &[u8], little: bool) -> f64 {
        macro_rules! get {
            ($t:ty, $n:expr) => {{
                let mut a = [0u8; $n];
                a.copy_from_slice(&b[..$n]);
                (if little { <$t>::from_le_bytes(a) } else { <$t>::from_be_bytes(a) }) as f64
            }};
        }
        match self {
            Scalar::I8 => b[0] as i8 as f64,
            Scalar::U8 => b[0] as f64,
            Scalar::I16 => get!(i16, 2),
            Scalar::U16 => get!(u16, 2),
            Scalar::I32 => get!(i32, 4),
            Scalar::U32 => get!(u32, 4),
            Scalar::I64 => get!(i64, 8),
            Scalar::U64 => get!(u64, 8),
            Scalar::F32 => get!(f32, 4),
            Scalar::F64 => get!(f64, 8),
        }
    }
}

/// Splits off the header: the lines up to and including the one `is_last` accepts.
fn header_lines<'a>(
    bytes: &'a [u8],
    context: &str,
    is_last: impl Fn(&str) -> bool,
) -> Result<(Vec<String>, &'a [u8]), SceneError> {
    let mut lines = Vec::new();
    let mut at = 0;
    while at < bytes.len() {
        let end = bytes[at..].iter().position(|&c| c == b'\n').map(|i| at + i).unwrap_or(bytes.len());
        let line = std::str::from_utf8(&bytes[at..end])
            .map_err(|_| parse_err(context, format!("header line {} is not text", lines.len() + 1)))?
            .trim_end_matches('\r')
            .to_string();
        at = (end + 1).min(bytes.len());
        let last = is_last(line.trim());
        lines.push(line);
        if last {
            return Ok((lines, &bytes[at..]));
        }
        if lines.len() > 10_000 {
            break;
        }
    }
    Err(parse_err(context, "the header never ends (no end_header / DATA line)"))
}

struct PlyElement {
    name: String,
    count: usize,
    /// (name, scalar type, list count type) per property.
    props: Vec<(String, Scalar, Option<Scalar>)>,
}

fn parse_ply(bytes: &[u8], context: &str, push: &mut impl FnMut(f64, f64, f64)) -> Result<(), SceneError> {
    if !bytes.starts_with(b"ply") {
        return Err(parse_err(context, "not a PLY file (it does not start with 'ply')"));
    }
    let (lines, body) = header_lines(bytes, context, |l| l == "end_header")?;
    let mut format = None;
    let mut elements: Vec<PlyElement> = Vec::new();
    for (i, line) in lines.iter().enumerate().skip(1) {
        let t: Vec<&str> = line.split_whitespace().collect();
        let bad = |what: &str| parse_err(context, format!("header line {}: {what}: '{line}'", i + 1));
        match t.first().copied() {
            None | Some("comment") | Some("obj_info") | Some("end_header") => {}
            Some("format") => {
                format = Some(match t.get(1).copied() {
                    Some("ascii") => None,
                    Some("binary_little_endian") => Some(true),
                    Some("binary_big_endian") => Some(false),
                    _ => return Err(bad("unknown format")),
                })
            }
            Some("element") => {
                let (Some(name), Some(count)) = (t.get(1), t.get(2).and_then(|c| c.parse::<usize>().ok())) else {
                    return Err(bad("expected 'element NAME COUNT'"));
                };
                elements.push(PlyElement { name: name.to_string(), count, props: Vec::new() });
            }
            Some("property") => {
                let Some(e) = elements.last_mut() else { return Err(bad("property before any element")) };
                if t.get(1) == Some(&"list") {
                    let (Some(ct), Some(it), Some(name)) =
                        (t.get(2).and_then(|s| Scalar::ply(s)), t.get(3).and_then(|s| Scalar::ply(s)), t.get(4))
                    else {
                        return Err(bad("expected 'property list COUNT_TYPE ITEM_TYPE NAME'"));
                    };
                    e.props.push((name.to_string(), it, Some(ct)));
                } else {
                    let (Some(ty), Some(name)) = (t.get(1).and_then(|s| Scalar::ply(s)), t.get(2)) else {
                        return Err(bad("expected 'property TYPE NAME' with a known type"));
                    };
                    e.props.push((name.to_string(), ty, None));
                }
            }
            Some(_) => return Err(bad("unknown header keyword")),
        }
    }
    let Some(format) = format else { return Err(parse_err(context, "the header has no 'format' line")) };
    let Some(vi) = elements.iter().position(|e| e.name == "vertex") else {
        return Err(parse_err(context, "the header declares no 'vertex' element"));
    };
    let col = |n: &str| -> Result<usize, SceneError> {
        let v = &elements[vi];
        match v.props.iter().position(|p| p.0 == n) {
            Some(i) if v.props[i].2.is_none() => Ok(i),
            Some(_) => Err(parse_err(context, format!("vertex property '{n}' is a list"))),
            None => Err(parse_err(context, format!("the vertex element has no '{n}' property"))),
        }
    };
    let (cx, cy, cz) = (col("x")?, col("y")?, col("z")?);
    match format {
        None => {
            let text = std::str::from_utf8(body).map_err(|_| parse_err(context, "ASCII PLY body is not text"))?;
            let mut rows = text.lines().map(str::trim).filter(|l| !l.is_empty());
            for (ei, e) in elements.iter().enumerate() {
                for k in 0..e.count {
                    let Some(row) = rows.next() else {
                        return Err(parse_err(
                            context,
                            format!("expected {} '{}' rows, the file ends after {k}", e.count, e.name),
                        ));
                    };
                    if ei != vi {
                        continue;
                    }
                    // Vertex rows: scalars in property order (list properties expand in place).
                    let tok: Vec<&str> = row.split_whitespace().collect();
                    let mut vals = vec![f64::NAN; e.props.len()];
                    let mut at = 0;
                    for (pi, (_, _, list)) in e.props.iter().enumerate() {
                        let n = if list.is_some() {
                            let n = tok.get(at).and_then(|s| s.parse::<f64>().ok()).unwrap_or(-1.0);
                            at += 1;
                            if n < 0.0 {
                                return Err(parse_err(context, format!("vertex {k}: bad list count")));
                            }
                            n as usize
                        } else {
                            1
                        };
                        if list.is_none() {
                            let Some(v) = tok.get(at).and_then(|s| s.parse::<f64>().ok()) else {
                                return Err(parse_err(
                                    context,
                                    format!("vertex {k}: expected {} numbers, got '{row}'", e.props.len()),
                                ));
                            };
                            vals[pi] = v;
                        }
                        at += n;
                    }
                    push(vals[cx], vals[cy], vals[cz]);
                }
            }
        }
        Some(little) => {
            let mut at = 0usize;
            let need = |at: usize, n: usize, e: &PlyElement, k: usize| -> Result<(), SceneError> {
                if at + n > body.len() {
                    Err(parse_err(
                        context,
                        format!("truncated: expected {} '{}' records, the data ends in record {k}", e.count, e.name),
                    ))
                } else {
                    Ok(())
                }
            };
            for (ei, e) in elements.iter().enumerate() {
                for k in 0..e.count {
                    let mut vals = [f64::NAN; 3];
                    for (pi, (_, ty, list)) in e.props.iter().enumerate() {
                        let n = match list {
                            Some(ct) => {
                                need(at, ct.size(), e, k)?;
                                let n = ct.read(&body[at..], little);
                                at += ct.size();
                                if !(0.0..1e9).contains(&n) {
                                    return Err(parse_err(context, format!("'{}' record {k}: bad list count", e.name)));
                                }
                                n as usize
                            }
                            None => 1,
                        };
                        need(at, n * ty.size(), e, k)?;
                        if ei == vi && list.is_none() {
                            let v = ty.read(&body[at..], little);
                            if pi == cx {
                                vals[0] = v;
                            } else if pi == cy {
                                vals[1] = v;
                            } else if pi == cz {
                                vals[2] = v;
                            }
                        }
                        at += n * ty.size();
                    }
                    if ei == vi {
                        push(vals[0], vals[1], vals[2]);
                    }
                }
                if ei == vi {
                    break; // nothing after the vertices is needed
                }
            }
        }
    }
    Ok(())
}

fn parse_pcd(bytes: &[u8], context: &str, push: &mut impl FnMut(f64, f64, f64)) -> Result<(), SceneError> {
    let (lines, body) = header_lines(bytes, context, |l| l.starts_with("DATA"))?;
    let mut fields: Vec<String> = Vec::new();
    let mut sizes: Vec<usize> = Vec::new();
    let mut types: Vec<char> = Vec::new();
    let mut counts: Vec<usize> = Vec::new();
    let (mut width, mut height, mut points) = (None, None, None);
    let mut data = "";
    for (i, line) in lines.iter().enumerate() {
        let t: Vec<&str> = line.split_whitespace().collect();
        let bad = |what: &str| parse_err(context, format!("header line {}: {what}: '{line}'", i + 1));
        let nums = || -> Result<Vec<usize>, SceneError> {
            t[1..].iter().map(|s| s.parse::<usize>().map_err(|_| bad("expected whole numbers"))).collect()
        };
        match t.first().copied() {
            None => {}
            Some(s) if s.starts_with('#') => {}
            Some("VERSION") | Some("VIEWPOINT") => {}
            Some("FIELDS") => fields = t[1..].iter().map(|s| s.to_string()).collect(),
            Some("SIZE") => sizes = nums()?,
            Some("TYPE") => {
                types = t[1..].iter().map(|s| s.chars().next().unwrap_or('?')).collect();
            }
            Some("COUNT") => counts = nums()?,
            Some("WIDTH") => width = nums()?.first().copied(),
            Some("HEIGHT") => height = nums()?.first().copied(),
            Some("POINTS") => points = nums()?.first().copied(),
            Some("DATA") => data = t.get(1).copied().unwrap_or(""),
            Some(_) => return Err(bad("unknown header keyword")),
        }
    }
    let n = fields.len();
    if counts.is_empty() {
        counts = vec![1; n];
    }
    if n == 0 || sizes.len() != n || types.len() != n || counts.len() != n {
        return Err(parse_err(
            context,
            format!(
                "FIELDS ({n}), SIZE ({}), TYPE ({}) and COUNT ({}) must list the same number of fields",
                sizes.len(),
                types.len(),
                counts.len()
            ),
        ));
    }
    let npoints = match (points, width, height) {
        (Some(p), _, _) => p,
        (None, Some(w), h) => {
            w.checked_mul(h.unwrap_or(1)).ok_or_else(|| parse_err(context, "WIDTH × HEIGHT overflows"))?
        }
        _ => return Err(parse_err(context, "the header gives neither POINTS nor WIDTH")),
    };
    let mut scalars = Vec::with_capacity(n);
    for i in 0..n {
        let s = match (types[i], sizes[i]) {
            ('F', 4) => Scalar::F32,
            ('F', 8) => Scalar::F64,
            ('I', 1) => Scalar::I8,
            ('I', 2) => Scalar::I16,
            ('I', 4) => Scalar::I32,
            ('I', 8) => Scalar::I64,
            ('U', 1) => Scalar::U8,
            ('U', 2) => Scalar::U16,
            ('U', 4) => Scalar::U32,
            ('U', 8) => Scalar::U64,
            (t, s) => return Err(parse_err(context, format!("field '{}': unknown TYPE {t} with SIZE {s}", fields[i]))),
        };
        scalars.push(s);
    }
    // Position of each field's first value in a record, in values (ascii) and bytes (binary).
    let mut value_at = Vec::with_capacity(n);
    let mut byte_at = Vec::with_capacity(n);
    let (mut v, mut b) = (0usize, 0usize);
    for i in 0..n {
        value_at.push(v);
        byte_at.push(b);
        // A record of more than 2^20 values is no point cloud (and its size must not overflow).
        if counts[i] == 0 || counts[i] > 1 << 20 {
            return Err(parse_err(
                context,
                format!("field '{}': COUNT {} must be in [1, 1048576]", fields[i], counts[i]),
            ));
        }
        v += counts[i];
        b += counts[i] * sizes[i];
    }
    let (values_per_point, record) = (v, b);
    let field = |name: &str| -> Result<usize, SceneError> {
        fields.iter().position(|f| f == name).ok_or_else(|| parse_err(context, format!("FIELDS has no '{name}'")))
    };
    let ix = [field("x")?, field("y")?, field("z")?];
    match data {
        "ascii" => {
            let text = std::str::from_utf8(body).map_err(|_| parse_err(context, "ASCII PCD data is not text"))?;
            let mut rows = text.lines().map(str::trim).filter(|l| !l.is_empty());
            for k in 0..npoints {
                let Some(row) = rows.next() else {
                    return Err(parse_err(context, format!("expected {npoints} points, the file ends after {k}")));
                };
                let tok: Vec<&str> = row.split_whitespace().collect();
                if tok.len() < values_per_point {
                    return Err(parse_err(
                        context,
                        format!("point {k}: expected {values_per_point} values, got '{row}'"),
                    ));
                }
                let mut xyz = [0.0; 3];
                for (a, &f) in ix.iter().enumerate() {
                    // PCL writes "nan" for missing returns; anything else must be a number.
                    let s = tok[value_at[f]];
                    xyz[a] = s.parse::<f64>().map_err(|_| {
                        parse_err(context, format!("point {k}: '{s}' is not a number (field '{}')", fields[f]))
                    })?;
                }
                push(xyz[0], xyz[1], xyz[2]);
            }
        }
        "binary" => {
            let need =
                npoints.checked_mul(record).ok_or_else(|| parse_err(context, "POINTS × record size overflows"))?;
            if body.len() < need {
                return Err(parse_err(
                    context,
                    format!(
                        "truncated: {npoints} points of {record} bytes need {} bytes of data, the file has {}",
                        need,
                        body.len()
                    ),
                ));
            }
            for k in 0..npoints {
                let r = &body[k * record..(k + 1) * record];
                let g = |f: usize| scalars[f].read(&r[byte_at[f]..], true);
                push(g(ix[0]), g(ix[1]), g(ix[2]));
            }
        }
        "binary_compressed" => {
            return Err(parse_err(
                context,
                "DATA binary_compressed is not supported: convert the file to ascii or binary (e.g. PCL's \
                 pcl_convert_pcd_ascii_binary FILE OUT 1)",
            ))
        }
        other => return Err(parse_err(context, format!("unknown DATA kind '{other}' (ascii or binary)"))),
    }
    Ok(())
}

fn parse_xyz(bytes: &[u8], context: &str, push: &mut impl FnMut(f64, f64, f64)) -> Result<(), SceneError> {
    let text = std::str::from_utf8(bytes).map_err(|_| parse_err(context, "not a text file"))?;
    let mut seen_data = false;
    for (i, raw) in text.lines().enumerate() {
        let line = raw.split('#').next().unwrap_or("").trim();
        if line.is_empty() {
            continue;
        }
        let tok: Vec<&str> = line.split(|c: char| c == ',' || c.is_whitespace()).filter(|s| !s.is_empty()).collect();
        let nums: Vec<Option<f64>> = tok.iter().take(3).map(|s| s.parse::<f64>().ok()).collect();
        match nums.as_slice() {
            [Some(x), Some(y), Some(z)] => {
                push(*x, *y, *z);
                seen_data = true;
            }
            _ if !seen_data && nums.iter().all(Option::is_none) => {} // a header line ("x,y,z")
            _ => {
                return Err(parse_err(
                    context,
                    format!("line {}: expected three numbers x y z, got '{}'", i + 1, raw.trim()),
                ))
            }
        }
    }
    Ok(())
}

/// How [`sense_cloud`] turns a point cloud into sensed spheres.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(default)]
pub struct CloudSettings {
    /// Pose of the cloud's frame in the robot's base frame (`base_from_cloud`; identity when
    /// the points are already in the base frame, else e.g. the camera's extrinsics).
    pub base_from_cloud: Pose,
    /// Keep only points inside this box of the base frame: [x_min, y_min, z_min, x_max, y_max,
    /// z_max] (m); `None` keeps all.
    pub crop_m: Option<[f64; 6]>,
    /// Drop points within this distance (m) of a noise-free obstacle, or inside one: the
    /// sensor's returns from the table the problem already models exactly (else they would
    /// become sensed spheres lying on it).
    pub drop_near_noise_free_m: f64,
    /// Drop points within this distance (m) of the robot's own collision geometry at the
    /// configuration given to [`sense_cloud`] (the start), or inside it: the sensor's returns
    /// from the robot itself (a head camera sees the arm), which would otherwise become sensed
    /// spheres on the robot. 0 keeps them.
    pub drop_near_robot_m: f64,
    /// Edge of the voxel grid's cells (m); one sphere per occupied cell. The default, 4 cm,
    /// gives spheres of about the paper's size (3–4 cm radius).
    pub voxel_m: f64,
    /// Cells with fewer points are dropped (1 keeps every point; 2–5 removes isolated speckle,
    /// at the cost of thin objects seen by few points).
    pub min_points: usize,
    /// Added to each sphere's radius beyond its farthest point (m): the surface between the
    /// samples, and a floor for a cell seen by one point.
    pub surface_margin_m: f64,
}

impl Default for CloudSettings {
    fn default() -> Self {
        Self {
            base_from_cloud: Pose::at([0.0; 3]),
            crop_m: None,
            drop_near_noise_free_m: 0.02,
            drop_near_robot_m: 0.03,
            voxel_m: 0.04,
            min_points: 1,
            surface_margin_m: 0.01,
        }
    }
}

impl CloudSettings {
    /// Checks every field.
    pub fn validate(&self) -> Result<(), SceneError> {
        let ctx = "point cloud settings";
        self.base_from_cloud.validate(&format!("{ctx}: base_from_cloud"))?;
        if let Some(c) = self.crop_m {
            if !c.iter().all(|v| v.is_finite()) || (0..3).any(|a| c[a] >= c[a + 3]) {
                return Err(field_err(ctx, "crop_m", format!("{c:?} is not a box (each min < max, finite)")));
            }
        }
        if !(self.drop_near_noise_free_m.is_finite() && self.drop_near_noise_free_m >= 0.0) {
            return Err(field_err(
                ctx,
                "drop_near_noise_free_m",
                format!("must be ≥ 0, got {}", self.drop_near_noise_free_m),
            ));
        }
        if !(self.drop_near_robot_m.is_finite() && self.drop_near_robot_m >= 0.0) {
            return Err(field_err(ctx, "drop_near_robot_m", format!("must be ≥ 0, got {}", self.drop_near_robot_m)));
        }
        if !(self.voxel_m.is_finite() && self.voxel_m >= 0.005) {
            return Err(field_err(ctx, "voxel_m", format!("must be at least 0.005 m, got {}", self.voxel_m)));
        }
        if self.min_points == 0 {
            return Err(field_err(ctx, "min_points", "must be at least 1"));
        }
        if !(self.surface_margin_m.is_finite() && self.surface_margin_m > 0.0) {
            return Err(field_err(ctx, "surface_margin_m", format!("must be > 0, got {}", self.surface_margin_m)));
        }
        Ok(())
    }
}

/// What [`sense_cloud`] did with the points.
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
pub struct CloudStats {
    /// Points given (finite ones).
    pub points_in: usize,
    /// Dropped: outside the crop box.
    pub outside_crop: usize,
    /// Dropped: within `drop_near_noise_free_m` of a noise-free obstacle.
    pub near_noise_free: usize,
    /// Dropped: within `drop_near_robot_m` of the robot at the given configuration.
    pub near_robot: usize,
    /// Dropped: in cells with fewer than `min_points` points.
    pub in_sparse_cells: usize,
    /// Points covered by the spheres.
    pub points_kept: usize,
    /// Spheres made.
    pub spheres: usize,
    /// Smallest and largest sphere radius (m).
    pub radius_range_m: [f64; 2],
}

/// The voxel cell of a point.
fn cell_of(p: &[f64; 3], voxel_m: f64) -> [i64; 3] {
    [(p[0] / voxel_m).floor() as i64, (p[1] / voxel_m).floor() as i64, (p[2] / voxel_m).floor() as i64]
}

/// Sensed spheres for a point cloud (module docs): points (in the cloud's frame) moved into
/// the base frame, cropped, cleared of the noise-free obstacles' returns and of the robot's own
/// (`robot_at`: the robot and its link poses at the start configuration), one sphere per
/// occupied voxel cell, in cell order (deterministic). Each sphere's radius is the distance from
/// its centre (the centroid of its cell's points) to the farthest of them plus
/// `surface_margin_m`, so every kept point lies inside the sphere made from it.
pub fn sense_cloud(
    points: &[[f64; 3]],
    noise_free: &[Obstacle],
    robot_at: Option<(&RobotModel, &LinkPoses)>,
    settings: &CloudSettings,
) -> Result<(Vec<SensedSphere>, CloudStats), SceneError> {
    settings.validate()?;
    // The robot's links with geometry and their enclosing spheres (a point beyond a link's
    // sphere plus the margin is not near it; the exact distance only for the others).
    let robot_links: Vec<(usize, Point3<f64>, f64)> = match robot_at {
        Some((robot, poses)) if settings.drop_near_robot_m > 0.0 => (0..robot.links().len())
            .filter(|&l| !robot.links()[l].shapes.is_empty())
            .map(|l| {
                let (c, r) = poses.link_bound_in_world(l);
                (l, c, r)
            })
            .collect(),
        _ => Vec::new(),
    };
    let near_robot = |q: &Point3<f64>| -> bool {
        let Some((robot, poses)) = robot_at else { return false };
        robot_links.iter().any(|&(l, c, r)| {
            (q - c).norm() - r <= settings.drop_near_robot_m
                && robot.signed_distance(poses, l, q) <= settings.drop_near_robot_m
        })
    };
    let base_from_cloud = settings.base_from_cloud.isometry();
    let mut stats = CloudStats { points_in: points.len(), ..Default::default() };
    let mut cells: BTreeMap<[i64; 3], Vec<[f64; 3]>> = BTreeMap::new();
    for p in points {
        let q = base_from_cloud * Point3::from(*p);
        let q = [q.x, q.y, q.z];
        if let Some(c) = settings.crop_m {
            if (0..3).any(|a| q[a] < c[a] || q[a] > c[a + 3]) {
                stats.outside_crop += 1;
                continue;
            }
        }
        if noise_free.iter().any(|o| o.signed_distance(&Point3::from(q)) <= settings.drop_near_noise_free_m) {
            stats.near_noise_free += 1;
            continue;
        }
        if near_robot(&Point3::from(q)) {
            stats.near_robot += 1;
            continue;
        }
        cells.entry(cell_of(&q, settings.voxel_m)).or_default().push(q);
    }
    let mut spheres = Vec::new();
    let mut range = [f64::INFINITY, 0.0f64];
    for pts in cells.values() {
        if pts.len() < settings.min_points {
            stats.in_sparse_cells += pts.len();
            continue;
        }
        let n = pts.len() as f64;
        let mut c = [0.0; 3];
        for p in pts {
            for a in 0..3 {
                c[a] += p[a] / n;
            }
        }
        let far = pts
            .iter()
            .map(|p| ((p[0] - c[0]).powi(2) + (p[1] - c[1]).powi(2) + (p[2] - c[2]).powi(2)).sqrt())
            .fold(0.0, f64::max);
        let r = far + settings.surface_margin_m;
        range = [range[0].min(r), range[1].max(r)];
        stats.points_kept += pts.len();
        spheres.push(SensedSphere { centre: c, radius_m: r, object: "cloud".into() });
    }
    stats.spheres = spheres.len();
    stats.radius_range_m = if spheres.is_empty() { [0.0, 0.0] } else { range };
    Ok((spheres, stats))
}

/// A synthetic cloud: points uniformly on the surfaces of `obstacles` (every face, no
/// occlusion), `points_per_m2` on average (each obstacle gets round(area × density) points,
/// at least one), each coordinate perturbed by N(0, noise_m²) (a depth sensor's own noise;
/// not the sensing model's σ, which moves whole sphere centres). Seeded through `rng`.
pub fn sample_cloud<R: rand::Rng + ?Sized>(
    obstacles: &[Obstacle],
    points_per_m2: f64,
    noise_m: f64,
    rng: &mut R,
) -> Vec<[f64; 3]> {
    use rand_distr::Distribution;
    let normal = rand_distr::Normal::new(0.0, noise_m.max(0.0)).expect("finite σ");
    let mut out = Vec::new();
    for o in obstacles {
        let iso = o.pose.isometry();
        let n = ((o.shape.area() * points_per_m2).round() as usize).max(1);
        for _ in 0..n {
            let p = iso * o.shape.sample_surface(rng);
            let e = if noise_m > 0.0 { [0; 3].map(|_| normal.sample(rng)) } else { [0.0; 3] };
            out.push([p.x + e[0], p.y + e[1], p.z + e[2]]);
        }
    }
    out
}

/// Writes points as a binary little-endian PLY (`float x, y, z`), atomically.
pub fn write_ply(path: &Path, points: &[[f64; 3]]) -> Result<(), SceneError> {
    let p = path.display().to_string();
    let mut b = format!(
        "ply\nformat binary_little_endian 1.0\ncomment written by ssdf\nelement vertex {}\nproperty float x\n\
         property float y\nproperty float z\nend_header\n",
        points.len()
    )
    .into_bytes();
    b.reserve(points.len() * 12);
    for q in points {
        for c in q {
            b.extend((*c as f32).to_le_bytes());
        }
    }
    let tmp = path.with_extension("partial");
    std::fs::write(&tmp, b).map_err(|source| SceneError::Io { path: p.clone(), source })?;
    std::fs::rename(&tmp, path).map_err(|source| SceneError::Io { path: p, source })
}

#[cfg(test)]
mod tests;
