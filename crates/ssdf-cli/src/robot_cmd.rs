//! `ssdf robot ...`: model info, forward kinematics, link distances.

use std::collections::BTreeMap;
use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use clap::{Args, Subcommand};
use serde::Serialize;
use ssdf_robot::{Point3, RobotModel, UrdfOptions};

/// Which robot to load.
#[derive(Args, Clone, Debug)]
pub struct RobotArgs {
    /// A URDF file (default: the built-in Fetch, no files needed).
    #[arg(long, value_name = "FILE")]
    pub urdf: Option<PathBuf>,
    /// Folder that `package://NAME/...` mesh paths resolve against (the package's own folder,
    /// or a folder holding packages).
    #[arg(long, value_name = "DIR", requires = "urdf")]
    pub package_root: Option<PathBuf>,
    /// Planning group: comma-separated joint names (default: the built-in's `arm_with_torso`, or
    /// every non-fixed joint of a URDF in tree order). Other joints are held at 0.
    #[arg(long, value_name = "J1,J2,...", value_delimiter = ',')]
    pub group: Option<Vec<String>>,
}

impl RobotArgs {
    /// Loads the robot these arguments name.
    pub fn load(&self) -> Result<RobotModel> {
        let model = match &self.urdf {
            None => RobotModel::fetch(),
            Some(path) => RobotModel::from_urdf_file(path, &UrdfOptions { package_root: self.package_root.clone() })?,
        };
        Ok(match &self.group {
            Some(g) => model.with_group(g).context("--group")?,
            None => model,
        })
    }
}

/// `ssdf robot` subcommands.
#[derive(Subcommand)]
pub enum RobotCommand {
    /// Joints (name, type, limits), planning group, distance links, collision geometry.
    ///
    /// Example: ssdf robot info --json
    ///          ssdf robot info --urdf fetch.urdf --package-root ./fetch_description --json
    #[command(verbatim_doc_comment)]
    Info {
        #[command(flatten)]
        robot: RobotArgs,
        /// Print JSON on stdout.
        #[arg(long)]
        json: bool,
    },
    /// Forward kinematics: every link's pose in the robot's base frame.
    ///
    /// Example: ssdf robot fk --q 0.1,1.32,1.4,-0.2,1.72,0,1.66,0 --json
    #[command(verbatim_doc_comment)]
    Fk {
        #[command(flatten)]
        robot: RobotArgs,
        /// Configuration: one value per planning-group joint, comma-separated (rad or m).
        #[arg(long, value_name = "V1,...,VN", allow_hyphen_values = true)]
        q: String,
        /// Print JSON on stdout.
        #[arg(long)]
        json: bool,
    },
    /// Signed distances (m, negative inside) from points to the distance links.
    ///
    /// FILE is a JSON array of [x, y, z] points in the base frame. With --urdf, every link that
    /// has collision geometry is reported.
    ///
    /// Example: echo '[[0.6,0,0.8],[0.2,0.1,1.0]]' > pts.json
    ///          ssdf robot distance --q 0.1,1.32,1.4,-0.2,1.72,0,1.66,0 --points pts.json --json
    #[command(verbatim_doc_comment)]
    Distance {
        #[command(flatten)]
        robot: RobotArgs,
        /// Configuration: one value per planning-group joint, comma-separated.
        #[arg(long, value_name = "V1,...,VN", allow_hyphen_values = true)]
        q: String,
        /// JSON file with an array of [x, y, z] points (m, base frame).
        #[arg(long, value_name = "FILE")]
        points: PathBuf,
        /// Print JSON on stdout.
        #[arg(long)]
        json: bool,
    },
}

/// Parses `--q` and checks it against the model (count, finiteness, limits).
pub fn parse_q(model: &RobotModel, text: &str) -> Result<Vec<f64>> {
    let q = text
        .split(',')
        .map(|s| {
            let s = s.trim();
            s.parse::<f64>().with_context(|| format!("--q: '{s}' is not a number"))
        })
        .collect::<Result<Vec<_>>>()?;
    model.check_configuration(&q).context("--q")?;
    Ok(q)
}

#[derive(Serialize)]
struct PoseJson {
    translation: [f64; 3],
    rotation_xyzw: [f64; 4],
}

#[derive(Serialize)]
struct FkJson {
    links: BTreeMap<String, PoseJson>,
}

#[derive(Serialize)]
struct DistanceJson<'a> {
    links: Vec<&'a str>,
    distances: Vec<Vec<f64>>,
}

/// Reads a JSON array of [x, y, z] points.
pub fn read_points(path: &PathBuf) -> Result<Vec<Point3<f64>>> {
    let text = std::fs::read_to_string(path).with_context(|| format!("--points: cannot read {}", path.display()))?;
    let raw: Vec<Vec<f64>> = serde_json::from_str(&text)
        .with_context(|| format!("--points {}: expected a JSON array of [x, y, z] arrays", path.display()))?;
    raw.iter()
        .enumerate()
        .map(|(i, p)| {
            if p.len() != 3 {
                bail!("--points {}: point {i} has {} coordinates, expected 3", path.display(), p.len());
            }
            if !p.iter().all(|v| v.is_finite()) {
                bail!("--points {}: point {i} is not finite", path.display());
            }
            Ok(Point3::new(p[0], p[1], p[2]))
        })
        .collect()
}

/// Runs a `robot` subcommand.
pub fn run(cmd: RobotCommand) -> Result<()> {
    match cmd {
        RobotCommand::Info { robot, json } => {
            let model = robot.load()?;
            let s = model.summary();
            if json {
                println!("{}", serde_json::to_string_pretty(&s)?);
            } else {
                println!("robot {} (root {}), {} DOF", s.name, s.root_link, s.dof);
                println!("planning group: {}", s.planning_group.join(", "));
                if let Some(t) = &s.tip_link {
                    println!("tip link: {t}");
                }
                println!("joints:");
                for j in &s.joints {
                    let lim = match j.limits {
                        Some(l) => format!("[{}, {}]", crate::fixed(l.lower, 4), crate::fixed(l.upper, 4)),
                        None => "-".into(),
                    };
                    let role = if j.held_value.is_none() && !j.in_group {
                        "fixed".to_string()
                    } else if j.in_group {
                        "group".to_string()
                    } else {
                        format!("held at {}", j.held_value.unwrap_or(0.0))
                    };
                    println!(
                        "  {:<28} {:<10} {:<14} {} -> {} ({role})",
                        j.name,
                        format!("{:?}", j.kind).to_lowercase(),
                        lim,
                        j.parent,
                        j.child
                    );
                }
                println!("distance links: {}", s.distance_links.join(", "));
                println!("collision geometry:");
                for l in s.links.iter().filter(|l| !l.shapes.is_empty()) {
                    let mut counts: BTreeMap<&str, usize> = BTreeMap::new();
                    for k in &l.shapes {
                        *counts.entry(k.as_str()).or_default() += 1;
                    }
                    let desc: Vec<String> = counts.iter().map(|(k, n)| format!("{n} {k}")).collect();
                    let hull = if l.hull_vertices > 0 {
                        format!(" ({} hull vertices)", l.hull_vertices)
                    } else {
                        String::new()
                    };
                    println!("  {:<28} {}{hull}", l.name, desc.join(", "));
                }
                println!("self-collision pairs checked: {}", s.self_collision_pairs.len());
            }
        }
        RobotCommand::Fk { robot, q, json } => {
            let model = robot.load()?;
            let q = parse_q(&model, &q)?;
            let mut poses = model.new_poses();
            model.fk(&q, &mut poses)?;
            let links = model
                .links()
                .iter()
                .enumerate()
                .map(|(i, l)| {
                    let w = poses.world_from_link(i);
                    let t = w.translation.vector;
                    let r = w.rotation.coords; // (i, j, k, w)
                    (l.name.clone(), PoseJson { translation: [t.x, t.y, t.z], rotation_xyzw: [r[0], r[1], r[2], r[3]] })
                })
                .collect();
            let out = FkJson { links };
            if json {
                println!("{}", serde_json::to_string_pretty(&out)?);
            } else {
                for (name, p) in &out.links {
                    println!(
                        "{name:<30} xyz [{:+.5}, {:+.5}, {:+.5}]  quat xyzw [{:+.5}, {:+.5}, {:+.5}, {:+.5}]",
                        p.translation[0],
                        p.translation[1],
                        p.translation[2],
                        p.rotation_xyzw[0],
                        p.rotation_xyzw[1],
                        p.rotation_xyzw[2],
                        p.rotation_xyzw[3]
                    );
                }
            }
        }
        RobotCommand::Distance { robot, q, points, json } => {
            let model = robot.load()?;
            let q = parse_q(&model, &q)?;
            let pts = read_points(&points)?;
            let mut poses = model.new_poses();
            model.fk(&q, &mut poses)?;
            let links: Vec<usize> = model.distance_links().to_vec();
            let mut d = vec![0.0; pts.len() * links.len()];
            model.signed_distances(&poses, &pts, &links, &mut d)?;
            let out = DistanceJson {
                links: links.iter().map(|&l| model.links()[l].name.as_str()).collect(),
                distances: d.chunks(links.len().max(1)).map(|c| c.to_vec()).collect(),
            };
            if json {
                println!("{}", serde_json::to_string(&out)?);
            } else {
                for (i, row) in out.distances.iter().enumerate() {
                    let (k, dmin) =
                        row.iter().enumerate().fold((0, f64::INFINITY), |a, (k, &v)| if v < a.1 { (k, v) } else { a });
                    println!("point {i}: nearest link {} at {dmin:+.4} m", out.links.get(k).unwrap_or(&"-"));
                }
            }
        }
    }
    Ok(())
}
