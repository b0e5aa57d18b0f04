//! Loading a robot from URDF (via `urdf-rs`), meshes as convex hulls.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};

use crate::geometry::{CollisionShape, ConvexHull, Geometry};
use crate::model::{JointKind, JointLimits, JointSpec, RobotModel};
use crate::stl::read_stl_vertices;
use crate::RobotError;

/// Options for loading a URDF.
#[derive(Clone, Debug, Default)]
pub struct UrdfOptions {
    /// Where `package://NAME/rest` mesh paths are looked up: first `ROOT/rest` (ROOT is the
    /// package's own folder), then `ROOT/NAME/rest` (ROOT holds packages). Without it (or when
    /// neither exists) the URDF's folder and its parent are tried the same way.
    pub package_root: Option<PathBuf>,
}

/// The XML reader's message without its debug dump of the event it stopped at (`&XmlEvent::…`).
fn readable_xml_error(message: &str) -> String {
    match message.find("XmlEvent") {
        Some(at) => {
            let head = message[..at].trim_end_matches(['&', ' ', ':', '(', '`']);
            format!("{head}: unexpected XML content")
        }
        None => message.to_string(),
    }
}

/// Converts a URDF pose (xyz, rpy with R = Rz(yaw)·Ry(pitch)·Rx(roll)) to an isometry.
pub(crate) fn pose(xyz: [f64; 3], rpy: [f64; 3]) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(xyz[0], xyz[1], xyz[2]),
        UnitQuaternion::from_euler_angles(rpy[0], rpy[1], rpy[2]),
    )
}

impl RobotModel {
    /// Loads a URDF file. The planning group defaults to every non-fixed joint in depth-first
    /// tree order; the distance links to every link with collision geometry; self-collision
    /// pairs are chosen by [`RobotModel::auto_self_collision_pairs`] (seed 0, 200 samples).
    pub fn from_urdf_file(path: &Path, options: &UrdfOptions) -> Result<Self, RobotError> {
        let text =
            std::fs::read_to_string(path).map_err(|source| RobotError::Io { path: path.to_path_buf(), source })?;
        let dir = path.parent().map(Path::to_path_buf).unwrap_or_else(|| PathBuf::from("."));
        Self::from_urdf_str(&text, &path.display().to_string(), &dir, options)
    }

    /// Loads URDF text; `source_name` names it in errors and `dir` resolves relative mesh paths.
    pub fn from_urdf_str(text: &str, source_name: &str, dir: &Path, options: &UrdfOptions) -> Result<Self, RobotError> {
        let robot = urdf_rs::read_from_string(text).map_err(|e| RobotError::Urdf {
            path: source_name.to_string(),
            message: readable_xml_error(&e.to_string()),
        })?;
        let mut hulls: HashMap<(PathBuf, [u64; 3]), Arc<ConvexHull>> = HashMap::new();
        let mut links = Vec::with_capacity(robot.links.len());
        for l in &robot.links {
            let mut shapes = Vec::new();
            for (ci, c) in l.collision.iter().enumerate() {
                let ctx = format!("{source_name}: link '{}' collision {ci}", l.name);
                let link_from_shape = pose(c.origin.xyz.0, c.origin.rpy.0);
                let geometry = match &c.geometry {
                    urdf_rs::Geometry::Sphere { radius } => Geometry::Sphere { radius_m: *radius },
                    urdf_rs::Geometry::Box { size } => Geometry::Box { half_extents_m: Vector3::from(size.0) * 0.5 },
                    urdf_rs::Geometry::Cylinder { radius, length } => {
                        Geometry::Cylinder { radius_m: *radius, half_length_m: length * 0.5 }
                    }
                    urdf_rs::Geometry::Capsule { radius, length } => {
                        Geometry::Capsule { radius_m: *radius, half_length_m: length * 0.5 }
                    }
                    urdf_rs::Geometry::Mesh { filename, scale } => {
                        let scale = scale.as_ref().map(|s| s.0).unwrap_or([1.0; 3]);
                        if scale.iter().any(|v| !v.is_finite() || *v == 0.0) {
                            return Err(RobotError::BadNumber {
                                context: ctx,
                                message: format!("mesh scale {scale:?} must be finite and non-zero"),
                            });
                        }
                        let file = resolve_mesh(filename, dir, options)?;
                        let key = (file.clone(), scale.map(f64::to_bits));
                        let hull = match hulls.get(&key) {
                            Some(h) => h.clone(),
                            None => {
                                let pts = read_mesh_vertices(&file)?;
                                let pts: Vec<Point3<f64>> = pts
                                    .into_iter()
                                    .map(|p| Point3::new(p.x * scale[0], p.y * scale[1], p.z * scale[2]))
                                    .collect();
                                let h = Arc::new(ConvexHull::from_points(&pts, &file.display().to_string())?);
                                hulls.insert(key, h.clone());
                                h
                            }
                        };
                        Geometry::ConvexMesh(hull)
                    }
                };
                shapes.push(CollisionShape::new(link_from_shape, geometry, &ctx)?);
            }
            links.push((l.name.clone(), shapes));
        }
        let mut joints = Vec::with_capacity(robot.joints.len());
        for j in &robot.joints {
            let kind = match j.joint_type {
                urdf_rs::JointType::Revolute => JointKind::Revolute,
                urdf_rs::JointType::Continuous => JointKind::Continuous,
                urdf_rs::JointType::Prismatic => JointKind::Prismatic,
                urdf_rs::JointType::Fixed => JointKind::Fixed,
                ref other => {
                    return Err(RobotError::Tree {
                        source_name: source_name.to_string(),
                        message: format!(
                        "joint '{}' has unsupported type {other:?} (supported: revolute, continuous, prismatic, fixed)",
                        j.name
                    ),
                    })
                }
            };
            let limits = match kind {
                JointKind::Revolute | JointKind::Prismatic => {
                    Some(JointLimits { lower: j.limit.lower, upper: j.limit.upper })
                }
                _ => None,
            };
            joints.push(JointSpec {
                name: j.name.clone(),
                kind,
                parent: j.parent.link.clone(),
                child: j.child.link.clone(),
                parent_from_joint: pose(j.origin.xyz.0, j.origin.rpy.0),
                axis: Vector3::from(j.axis.xyz.0),
                limits,
                velocity_limit: (j.limit.velocity.is_finite() && j.limit.velocity > 0.0).then_some(j.limit.velocity),
            });
        }
        let name = if robot.name.is_empty() { source_name.to_string() } else { robot.name.clone() };
        let mut model = RobotModel::assemble(name, source_name, links, joints)?;
        use rand::SeedableRng;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
        model.auto_self_collision_pairs(&mut rng, 200);
        Ok(model)
    }
}

/// Finds the file a URDF mesh `filename` refers to.
fn resolve_mesh(filename: &str, dir: &Path, options: &UrdfOptions) -> Result<PathBuf, RobotError> {
    let mut tried = Vec::new();
    let candidates: Vec<PathBuf> = if let Some(rest) = filename.strip_prefix("package://") {
        let (pkg, rel) = rest.split_once('/').unwrap_or((rest, ""));
        let mut c = Vec::new();
        let mut roots: Vec<PathBuf> = options.package_root.iter().cloned().collect();
        roots.push(dir.to_path_buf());
        if let Some(parent) = dir.parent() {
            roots.push(parent.to_path_buf());
        }
        for r in roots {
            c.push(r.join(rel));
            c.push(r.join(pkg).join(rel));
        }
        c
    } else if let Some(abs) = filename.strip_prefix("file://") {
        vec![PathBuf::from(abs)]
    } else {
        let p = PathBuf::from(filename);
        if p.is_absolute() {
            vec![p]
        } else {
            vec![dir.join(p)]
        }
    };
    for c in candidates {
        if c.is_file() {
            return Ok(c);
        }
        tried.push(c.display().to_string());
    }
    Err(RobotError::Mesh {
        path: filename.to_string(),
        message: format!(
            "file not found (tried: {}){}",
            tried.join(", "),
            if options.package_root.is_none() && filename.starts_with("package://") {
                "; pass --package-root DIR"
            } else {
                ""
            }
        ),
    })
}

/// Reads the vertices of a mesh file by extension: STL (binary/ASCII) or OBJ.
fn read_mesh_vertices(path: &Path) -> Result<Vec<Point3<f64>>, RobotError> {
    let ext = path.extension().and_then(|e| e.to_str()).unwrap_or("").to_ascii_lowercase();
    match ext.as_str() {
        "stl" => read_stl_vertices(path),
        "obj" => {
            let text =
                std::fs::read_to_string(path).map_err(|source| RobotError::Io { path: path.to_path_buf(), source })?;
            let mut out = Vec::new();
            for (n, line) in text.lines().enumerate() {
                let mut it = line.split_whitespace();
                if it.next() == Some("v") {
                    let v: Vec<f64> = it.take(3).map(|s| s.parse::<f64>()).collect::<Result<_, _>>().map_err(|_| {
                        RobotError::Mesh {
                            path: path.display().to_string(),
                            message: format!("line {}: bad vertex '{}'", n + 1, line.trim()),
                        }
                    })?;
                    if v.len() != 3 {
                        return Err(RobotError::Mesh {
                            path: path.display().to_string(),
                            message: format!("line {}: vertex needs 3 coordinates", n + 1),
                        });
                    }
                    out.push(Point3::new(v[0], v[1], v[2]));
                }
            }
            Ok(out)
        }
        _ => Err(RobotError::Mesh {
            path: path.display().to_string(),
            message: format!("unsupported mesh format '.{ext}' for collision (STL and OBJ are supported)"),
        }),
    }
}

#[cfg(test)]
mod message_tests {
    #[test]
    fn xml_event_dumps_are_left_out() {
        let m = super::readable_xml_error("Unexpected event: &XmlEvent::Characters(\"x\") at 3:4");
        assert_eq!(m, "Unexpected event: unexpected XML content");
        assert_eq!(super::readable_xml_error("No elements found"), "No elements found");
    }
}
