//! The pictures of a problem and its paths: the scene's top and side views with tip traces
//! (`scene.png`), the risk along each path and the nearest margin against the truth
//! (`risk.png`), and the 3-D view's scene (`view.html`). `ssdf scene render` and `ssdf demo`
//! draw with them.

use std::path::Path;

use nalgebra::Point3;
use ssdf_model::{DistanceEval, DistanceModel};
use ssdf_plan::PlanReport;
use ssdf_risk::{waypoint_state_indices, RiskEstimate};
use ssdf_robot::{LinkPoses, RobotModel};
use ssdf_scene::{state_sphere_risks, Obstacle, Primitive, Problem};
use ssdf_viz::viewer::{Solid, SolidShape, ViewerLink, ViewerPath, ViewerRobot, ViewerScene};
use ssdf_viz::{palette, plot_views, Layer, Panel, Series, Shape2, View};

use crate::BenchError;

/// One planned path to draw: its names, its path file, the states `ssdf risk` checks along it
/// (`ssdf_risk::path_states`) and its Monte-Carlo estimate.
pub struct DemoPath {
    /// Legend name (`uncertainty-unaware (RRT-Connect, 0 % inflation)`).
    pub name: String,
    /// Short name (`unaware`).
    pub short: String,
    /// The plan.
    pub report: PlanReport,
    /// The checked states along it (empty without a path).
    pub states: Vec<Vec<f64>>,
    /// Its Monte-Carlo risk, where it has a path.
    pub mc: Option<RiskEstimate>,
}

/// The path's colour in every figure: [`palette::UNAWARE`] for a baseline, [`palette::PROPOSED`]
/// for the proposed planner's.
pub fn path_colour(pl: &DemoPath) -> (u8, u8, u8) {
    if pl.report.method == "inflated" {
        palette::UNAWARE
    } else {
        palette::PROPOSED
    }
}

/// Per-state and per-sphere risk estimates along one path ([`path_risks`]).
pub struct PathRisks {
    /// Per checked state: 1 − Π_r (1 − Q(m_r/σ)), the state's estimated collision probability.
    pub per_state: Vec<f64>,
    /// Per sensed sphere: its largest Q(m_r/σ) along the path.
    pub per_sphere: Vec<f64>,
}

/// [`PathRisks`] of `states` on `p`'s sensed spheres.
pub fn path_risks(robot: &RobotModel, p: &Problem, states: &[Vec<f64>]) -> PathRisks {
    let spheres = p.sphere_list();
    let sigma = p.sensing.sigma_m();
    let mut per_state = Vec::with_capacity(states.len());
    let mut per_sphere = vec![0.0f64; spheres.len()];
    for q in states {
        let r = state_sphere_risks(robot, q, &spheres, sigma);
        per_state.push(1.0 - r.iter().map(|x| 1.0 - x).product::<f64>());
        for (w, x) in per_sphere.iter_mut().zip(&r) {
            *w = w.max(*x);
        }
    }
    PathRisks { per_state, per_sphere }
}

/// The panels of `risk.png`: the collision probability along every path (per-state estimate and
/// the planner's per-waypoint bound), then per path the nearest link–sphere margin by `model`
/// (μ ± σ) against the true margin of the same pair.
pub fn risk_panels(
    robot: &RobotModel,
    model: &dyn DistanceModel,
    p: &Problem,
    planned: &[DemoPath],
    risks: &[PathRisks],
) -> Result<Vec<Panel>, BenchError> {
    let frac = |i: usize, n: usize| i as f64 / (n.max(2) - 1) as f64;
    let mut risk_series = Vec::new();
    for (k, pl) in planned.iter().enumerate() {
        let color = path_colour(pl);
        let per_state = &risks[k].per_state;
        risk_series.push(Series {
            label: format!("{}: each state's estimated collision probability", pl.short),
            points: per_state
                .iter()
                .enumerate()
                .map(|(i, r)| (frac(i, per_state.len()), r.max(1e-12).log10()))
                .collect(),
            color,
            dashed: false,
        });
        if !pl.report.waypoint_risk.is_empty() {
            // The planner's bound on the path up to each waypoint (the running sum of its
            // waypoint terms), held over the states since the previous waypoint, which that
            // waypoint's term covers: at least the collision probability of every state before.
            let idx = waypoint_state_indices(&pl.report.waypoints);
            let n = pl.states.len();
            let (mut so_far, mut prev, mut points) = (0.0, 0, Vec::new());
            for (r, &i) in pl.report.waypoint_risk.iter().zip(&idx) {
                so_far += r;
                for state in prev..=i.max(prev) {
                    points.push((frac(state, n), so_far.max(1e-12).log10()));
                }
                prev = i + 1;
            }
            risk_series.push(Series {
                label: format!("{}: planner's bound on the path up to here", pl.short),
                points,
                color: palette::BOUND,
                dashed: true,
            });
        }
    }
    let mut panels = vec![Panel {
        title: "Collision probability along the paths".into(),
        x_label: "fraction of the path".into(),
        y_label: "log10 collision probability".into(),
        series: risk_series,
    }];
    for pl in planned {
        if pl.states.len() < 2 {
            continue;
        }
        let m = nearest_margins(robot, model, p, &pl.states, 150)?;
        let cm = |v: f64| 100.0 * v;
        panels.push(Panel {
            title: format!("{}: nearest link–sphere margin, model against truth", pl.short),
            x_label: "fraction of the path".into(),
            y_label: "margin μ − r (cm)".into(),
            series: vec![
                Series {
                    label: "μ − r (model)".into(),
                    points: m.iter().map(|x| (x.0, cm(x.1))).collect(),
                    color: palette::MODEL,
                    dashed: false,
                },
                Series {
                    label: "μ + σ − r (model)".into(),
                    points: m.iter().map(|x| (x.0, cm(x.1 + x.2))).collect(),
                    color: palette::MODEL_PLUS_SIGMA,
                    dashed: true,
                },
                Series {
                    label: "μ − σ − r (model)".into(),
                    points: m.iter().map(|x| (x.0, cm(x.1 - x.2))).collect(),
                    color: palette::MODEL_MINUS_SIGMA,
                    dashed: true,
                },
                Series {
                    label: "true margin of the same pair".into(),
                    points: m.iter().map(|x| (x.0, cm(x.3))).collect(),
                    color: palette::TRUTH,
                    dashed: false,
                },
            ],
        });
    }
    Ok(panels)
}

fn solid(o: &Obstacle) -> Solid {
    let shape = match o.shape {
        Primitive::Box { size_m } => SolidShape { r#box: Some(size_m), ..Default::default() },
        Primitive::Cylinder { radius_m, height_m } => {
            SolidShape { cylinder: Some([radius_m, height_m]), ..Default::default() }
        }
        Primitive::Sphere { radius_m } => SolidShape { sphere: Some(radius_m), ..Default::default() },
    };
    Solid { name: o.name.clone(), shape, position: o.pose.position, quaternion: o.pose.orientation_xyzw }
}

/// The tip link's positions (base frame, m) along `states`; empty without a tip link.
pub fn tip_trace(robot: &RobotModel, states: &[Vec<f64>]) -> Vec<[f64; 3]> {
    let Some(tip) = robot.tip_link() else { return Vec::new() };
    let mut poses = robot.new_poses();
    states
        .iter()
        .map(|q| {
            robot.fk_unchecked(q, &mut poses);
            poses.world_from_link(tip).translation.vector.into()
        })
        .collect()
}

/// Per state: the nearest (link, sphere) pair by the network's margin μ − r, with its σ and the
/// true margin of the same pair. Subsampled to at most `max` states.
pub fn nearest_margins(
    robot: &RobotModel,
    model: &dyn DistanceModel,
    p: &Problem,
    states: &[Vec<f64>],
    max: usize,
) -> Result<Vec<(f64, f64, f64, f64)>, BenchError> {
    let pts: Vec<[f64; 3]> = p.sensed_spheres.iter().map(|s| s.centre).collect();
    let step = states.len().div_ceil(max.max(1)).max(1);
    let mut out = Vec::new();
    let mut e = DistanceEval::default();
    let mut poses = robot.new_poses();
    // The model's columns: links (the network), or single shapes (the exact geometry).
    let cols = ssdf_plan::model_columns(robot, model)?;
    for (i, q) in states.iter().enumerate().step_by(step) {
        model.eval_points_no_jacobian(q, &pts, &mut e)?;
        let mut best = (f64::INFINITY, 0.0, 0, 0);
        for (si, s) in p.sensed_spheres.iter().enumerate() {
            for k in 0..e.n_links {
                let m = e.mean(si, k) - s.radius_m;
                if m < best.0 {
                    best = (m, e.std(si, k), si, k);
                }
            }
        }
        robot.fk_unchecked(q, &mut poses);
        let s = &p.sensed_spheres[best.2];
        let truth = cols[best.3].distance(robot, &poses, &Point3::from(s.centre)) - s.radius_m;
        out.push((i as f64 / (states.len() - 1).max(1) as f64, best.0, best.1, truth));
    }
    Ok(out)
}

/// The 3-D view's scene (`ssdf_viz::viewer`): the problem, the robot's collision spheres, and
/// each path with its poses, per-state risk, per-sphere risk and bounds ([`path_risks`]).
pub fn viewer_scene(robot: &RobotModel, p: &Problem, planned: &[DemoPath], risks: &[PathRisks]) -> ViewerScene {
    let links: Vec<usize> = (0..robot.links().len()).filter(|&l| !robot.links()[l].shapes.is_empty()).collect();
    let robot_view = ViewerRobot {
        links: links
            .iter()
            .map(|&l| ViewerLink {
                name: robot.links()[l].name.clone(),
                spheres: robot.links()[l]
                    .shapes
                    .iter()
                    .map(|s| {
                        let (c, r) = s.bounding_sphere_in_link();
                        [c.x, c.y, c.z, r]
                    })
                    .collect(),
            })
            .collect(),
    };
    let mut poses = robot.new_poses();
    let paths = planned
        .iter()
        .enumerate()
        .filter(|(_, pl)| !pl.states.is_empty())
        .map(|(k, pl)| ViewerPath {
            name: format!("{} — {}", pl.name, pl.report.status),
            short: pl.short.clone(),
            color: palette::hex(path_colour(pl)),
            poses: pl
                .states
                .iter()
                .map(|q| {
                    robot.fk_unchecked(q, &mut poses);
                    links
                        .iter()
                        .map(|&l| {
                            let w = poses.world_from_link(l);
                            let t = w.translation.vector;
                            let r = w.rotation.coords; // (i, j, k, w)
                            [t.x, t.y, t.z, r[0], r[1], r[2], r[3]]
                        })
                        .collect()
                })
                .collect(),
            state_risk: risks[k].per_state.clone(),
            waypoint_bound: (!pl.report.waypoint_risk.is_empty()).then(|| pl.report.waypoint_risk.clone()),
            waypoint_state: (!pl.report.waypoint_risk.is_empty()).then(|| waypoint_state_indices(&pl.report.waypoints)),
            sphere_risk: risks[k].per_sphere.clone(),
            tip: tip_trace(robot, &pl.states),
            mc_risk: pl.mc.as_ref().map(|m| m.risk),
            ci95: pl.mc.as_ref().map(|m| m.ci95),
            bound: pl.report.risk_bound,
            length_rad: pl.report.path_length_rad,
        })
        .collect();
    let sigma = p.sensing.sigma_m();
    let look_at = p
        .true_geometry
        .iter()
        .find(|o| o.name == "Can1")
        .or(p.noise_free.iter().find(|o| o.name == "Can1"))
        .map(|o| o.pose.position)
        .unwrap_or([0.7, 0.0, 0.8]);
    ViewerScene {
        title: format!("{} — {} sensed spheres, σ = {} cm", p.name, p.sensed_spheres.len(), 100.0 * sigma),
        look_at,
        noise_free: p.noise_free.iter().map(solid).collect(),
        true_geometry: p.true_geometry.iter().map(solid).collect(),
        sphere_centres: p.sensed_spheres.iter().map(|s| s.centre).collect(),
        sphere_radii: p.sensed_spheres.iter().map(|s| s.radius_m).collect(),
        sphere_sigma: vec![sigma; p.sensed_spheres.len()],
        sigma_min: sigma,
        sigma_max: sigma,
        robot: robot_view,
        selected: planned
            .iter()
            .filter(|pl| !pl.states.is_empty())
            .position(|pl| pl.report.method == "proposed")
            .unwrap_or(0),
        bound_color: palette::hex(palette::BOUND),
        play_s: 5.0,
        paths,
    }
}

/// 2-D convex hull (monotone chain).
fn hull2(mut pts: Vec<(f64, f64)>) -> Vec<(f64, f64)> {
    pts.sort_by(|a, b| a.partial_cmp(b).unwrap_or(std::cmp::Ordering::Equal));
    pts.dedup();
    if pts.len() < 3 {
        return pts;
    }
    let cross = |o: (f64, f64), a: (f64, f64), b: (f64, f64)| (a.0 - o.0) * (b.1 - o.1) - (a.1 - o.1) * (b.0 - o.0);
    let mut lower: Vec<(f64, f64)> = Vec::new();
    for &p in &pts {
        while lower.len() >= 2 && cross(lower[lower.len() - 2], lower[lower.len() - 1], p) <= 0.0 {
            lower.pop();
        }
        lower.push(p);
    }
    let mut upper: Vec<(f64, f64)> = Vec::new();
    for &p in pts.iter().rev() {
        while upper.len() >= 2 && cross(upper[upper.len() - 2], upper[upper.len() - 1], p) <= 0.0 {
            upper.pop();
        }
        upper.push(p);
    }
    lower.pop();
    upper.pop();
    lower.extend(upper);
    lower
}

/// Points on an obstacle's surface outline (corners of boxes, rims of cylinders), base frame.
fn outline_points(o: &Obstacle) -> Vec<Point3<f64>> {
    let iso = o.pose.isometry();
    let local: Vec<Point3<f64>> = match o.shape {
        Primitive::Box { size_m } => {
            let h = [0.5 * size_m[0], 0.5 * size_m[1], 0.5 * size_m[2]];
            (0..8)
                .map(|i| {
                    Point3::new(
                        if i & 1 == 0 { -h[0] } else { h[0] },
                        if i & 2 == 0 { -h[1] } else { h[1] },
                        if i & 4 == 0 { -h[2] } else { h[2] },
                    )
                })
                .collect()
        }
        Primitive::Cylinder { radius_m, height_m } => (0..48)
            .map(|i| {
                let a = (i % 24) as f64 / 24.0 * std::f64::consts::TAU;
                Point3::new(
                    radius_m * a.cos(),
                    radius_m * a.sin(),
                    if i < 24 { -0.5 * height_m } else { 0.5 * height_m },
                )
            })
            .collect(),
        Primitive::Sphere { radius_m } => (0..64)
            .map(|i| {
                let a = i as f64 / 64.0 * std::f64::consts::TAU;
                Point3::new(radius_m * a.cos(), radius_m * a.sin(), 0.0)
            })
            .chain((0..64).map(|i| {
                let a = i as f64 / 64.0 * std::f64::consts::TAU;
                Point3::new(radius_m * a.cos(), 0.0, radius_m * a.sin())
            }))
            .collect(),
    };
    local.iter().map(|p| iso * p).collect()
}

fn robot_circles(robot: &RobotModel, poses: &LinkPoses, axes: (usize, usize)) -> Vec<Shape2> {
    let mut out = Vec::new();
    for l in 0..robot.links().len() {
        let w = poses.world_from_link(l);
        for s in &robot.links()[l].shapes {
            let (c, r) = s.bounding_sphere_in_link();
            let c = w * c;
            out.push(Shape2::Circle { centre: (c[axes.0], c[axes.1]), radius: r });
        }
    }
    out
}

/// Draws the top (x–y) and side (x–z) views of a problem.
pub fn render(p: &Problem, robot: &RobotModel, out: &Path) -> Result<(), BenchError> {
    render_with(p, robot, out, &[])
}

/// A path drawn over the scene views: its tip trace (base frame, m), legend label and colour.
pub struct Trace {
    /// Legend label.
    pub label: String,
    /// RGB colour.
    pub color: (u8, u8, u8),
    /// Tip positions.
    pub points: Vec<[f64; 3]>,
}

/// [`render`] with tip traces of paths drawn on top.
pub fn render_with(p: &Problem, robot: &RobotModel, out: &Path, traces: &[Trace]) -> Result<(), BenchError> {
    let mut poses_start = robot.new_poses();
    let mut poses_goal = robot.new_poses();
    robot.fk(&p.start, &mut poses_start)?;
    robot.fk(&p.goal, &mut poses_goal)?;
    let view = |title: &str, axes: (usize, usize), ylab: &str| {
        let poly =
            |o: &Obstacle| Shape2::Polygon(hull2(outline_points(o).iter().map(|q| (q[axes.0], q[axes.1])).collect()));
        View {
            title: title.into(),
            x_label: "x (m, robot base frame)".into(),
            y_label: ylab.into(),
            layers: vec![
                Layer {
                    label: "table (noise-free)".into(),
                    color: palette::TABLE,
                    fill_alpha: 0.25,
                    stroke_px: 1,
                    shapes: p.noise_free.iter().map(poly).collect(),
                },
                Layer {
                    label: format!(
                        "sensed spheres ({}, σ = {} cm)",
                        p.sensed_spheres.len(),
                        100.0 * p.sensing.sigma_m()
                    ),
                    color: palette::SENSED,
                    fill_alpha: 0.15,
                    stroke_px: 1,
                    shapes: p
                        .sensed_spheres
                        .iter()
                        .map(|s| Shape2::Circle { centre: (s.centre[axes.0], s.centre[axes.1]), radius: s.radius_m })
                        .collect(),
                },
                // The true objects over the spheres that cover them, so they stay visible.
                Layer {
                    label: "true objects (hidden from the planner)".into(),
                    color: palette::TRUTH,
                    fill_alpha: 0.45,
                    stroke_px: 2,
                    shapes: p.true_geometry.iter().map(poly).collect(),
                },
                Layer {
                    label: "robot at start".into(),
                    color: palette::ROBOT_START,
                    fill_alpha: 0.2,
                    stroke_px: 1,
                    shapes: robot_circles(robot, &poses_start, axes),
                },
                Layer {
                    label: "robot at goal".into(),
                    color: palette::ROBOT_GOAL,
                    fill_alpha: 0.2,
                    stroke_px: 1,
                    shapes: robot_circles(robot, &poses_goal, axes),
                },
            ]
            .into_iter()
            .chain(traces.iter().map(|t| Layer {
                label: t.label.clone(),
                color: t.color,
                fill_alpha: 0.0,
                stroke_px: 3,
                shapes: vec![Shape2::Polyline(t.points.iter().map(|q| (q[axes.0], q[axes.1])).collect())],
            }))
            .collect(),
        }
    };
    let views = [view(&format!("{}: top view", p.name), (0, 1), "y (m)"), view("side view", (0, 2), "z (m)")];
    plot_views(out, &views, 1600, 800)?;
    Ok(())
}
