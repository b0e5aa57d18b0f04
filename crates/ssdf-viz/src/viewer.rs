//! The interactive 3-D view: one self-contained HTML file (three.js and the scene data
//! embedded, works offline from `file://`) showing the table, the true objects, the sensed
//! spheres (coloured by their contribution to a path's risk, or by σ), the robot's collision
//! spheres animated along each path (play / scrub / switch), the tip traces and the per-state
//! risk along the path. The data layout is [`ViewerScene`]; the page is
//! `assets/viewer.html`; three.js r170 from npm is vendored in `assets/three/` (MIT,
//! `scripts/vendor-three.sh` refreshes it).
//!
//! The page reports its own health for headless tests: the element `#ssdf-status` gets
//! `data-state="rendered"` after the first frame, or `data-state="error"` with the messages of
//! any uncaught error, rejected promise or `console.error`; and `data-selected` (the shown
//! path's short name), `data-colours` (distinct sphere colours), `data-overlap` (px² of the
//! control panel over the robot's projected bounding box), `data-play-ms` (how long the last
//! playback took to reach the path's end). The URL fragment `#play` starts playback on open,
//! `s=N` sets its duration (s), `colour=sigma` colours the spheres by σ, `norender` draws the
//! 3-D scene once only (timing tests under software rendering); e.g. `view.html#play&s=2`.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::VizError;

static TEMPLATE: &str = include_str!("../assets/viewer.html");
static THREE: &str = include_str!("../assets/three/three.module.min.js");
static ORBIT: &str = include_str!("../assets/three/OrbitControls.js");

/// Shape of a solid, in its own frame (metres): exactly one field set.
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
pub struct SolidShape {
    /// Box full extents (x, y, z).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub r#box: Option<[f64; 3]>,
    /// Cylinder along the local z axis: [radius, height].
    #[serde(skip_serializing_if = "Option::is_none")]
    pub cylinder: Option<[f64; 2]>,
    /// Sphere radius.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub sphere: Option<f64>,
}

/// A solid placed in the robot's base frame.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct Solid {
    /// Name (shown nowhere yet; kept for tools reading the data).
    pub name: String,
    /// Shape.
    pub shape: SolidShape,
    /// Position (m).
    pub position: [f64; 3],
    /// Orientation quaternion [x, y, z, w].
    pub quaternion: [f64; 4],
}

/// One robot link: its collision spheres in the link frame, [x, y, z, radius] (m).
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct ViewerLink {
    /// Link name.
    pub name: String,
    /// Spheres [x, y, z, r] in the link frame.
    pub spheres: Vec<[f64; 4]>,
}

/// The robot.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct ViewerRobot {
    /// Links with geometry, in the order of each state's poses.
    pub links: Vec<ViewerLink>,
}

/// One path to animate.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct ViewerPath {
    /// Name in the selector.
    pub name: String,
    /// Short name for the table.
    pub short: String,
    /// CSS colour.
    pub color: String,
    /// Per state (the path at the collision checker's resolution), per link:
    /// [px, py, pz, qx, qy, qz, qw] (base frame).
    pub poses: Vec<Vec<[f64; 7]>>,
    /// Per state: the estimated collision probability of that state alone.
    pub state_risk: Vec<f64>,
    /// Per waypoint: the planner's risk bound (proposed planner only).
    pub waypoint_bound: Option<Vec<f64>>,
    /// Per waypoint: its index in `poses` (where to draw `waypoint_bound`).
    pub waypoint_state: Option<Vec<usize>>,
    /// Per sensed sphere: its largest single-state collision probability along the path.
    pub sphere_risk: Vec<f64>,
    /// Tip positions per state (m).
    pub tip: Vec<[f64; 3]>,
    /// Monte-Carlo risk of the path.
    pub mc_risk: Option<f64>,
    /// Its 95 % interval.
    pub ci95: Option<[f64; 2]>,
    /// The planner's path risk bound (proposed planner only).
    pub bound: Option<f64>,
    /// Joint-space length (rad).
    pub length_rad: f64,
}

/// Everything the page shows.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct ViewerScene {
    /// Title.
    pub title: String,
    /// Camera target (m).
    pub look_at: [f64; 3],
    /// Noise-free obstacles (drawn solid).
    pub noise_free: Vec<Solid>,
    /// True object geometry, hidden from the planner (drawn translucent).
    pub true_geometry: Vec<Solid>,
    /// Observed sphere centres (m).
    pub sphere_centres: Vec<[f64; 3]>,
    /// Sphere radii (m).
    pub sphere_radii: Vec<f64>,
    /// Sensor σ per sphere (m).
    pub sphere_sigma: Vec<f64>,
    /// Smallest σ.
    pub sigma_min: f64,
    /// Largest σ.
    pub sigma_max: f64,
    /// The robot.
    pub robot: ViewerRobot,
    /// Paths (at least one).
    pub paths: Vec<ViewerPath>,
    /// The path shown when the page opens (index into `paths`).
    #[serde(default)]
    pub selected: usize,
    /// CSS colour of the planner's bound in the chart.
    #[serde(default = "default_bound_color")]
    pub bound_color: String,
    /// Playback duration of a whole path (s), whatever its number of states.
    #[serde(default = "default_play_s")]
    pub play_s: f64,
}

fn default_bound_color() -> String {
    crate::palette::hex(crate::palette::BOUND)
}

fn default_play_s() -> f64 {
    5.0
}

/// Renders the page for `scene` as a string.
pub fn viewer_html(scene: &ViewerScene) -> Result<String, VizError> {
    if scene.paths.is_empty() || scene.paths.iter().any(|p| p.poses.is_empty()) {
        return Err(VizError::Empty("3-D view (no path states)".into()));
    }
    if scene.selected >= scene.paths.len() || !(scene.play_s.is_finite() && scene.play_s > 0.0) {
        return Err(VizError::Draw {
            path: "3-D view".into(),
            message: format!(
                "selected path {} of {}, playback {} s: the selection must name a path and the playback be > 0 s",
                scene.selected,
                scene.paths.len(),
                scene.play_s
            ),
        });
    }
    let data =
        serde_json::to_string(scene).map_err(|e| VizError::Draw { path: "3-D view".into(), message: e.to_string() })?;
    // Inside <script> elements the only sequence to avoid is "</" (closing tag).
    let data = data.replace("</", "<\\/");
    Ok(TEMPLATE.replacen("/*__DATA__*/", &data, 1).replacen("/*__THREE__*/", THREE, 1).replacen(
        "/*__ORBIT__*/",
        ORBIT,
        1,
    ))
}

/// Writes the page to `path` atomically.
pub fn write_viewer(path: &Path, scene: &ViewerScene) -> Result<(), VizError> {
    let html = viewer_html(scene)?;
    let p = path.display().to_string();
    let tmp = path.with_extension("partial.html");
    std::fs::write(&tmp, html).map_err(|e| VizError::Draw { path: p.clone(), message: e.to_string() })?;
    std::fs::rename(&tmp, path).map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        VizError::Draw { path: p, message: e.to_string() }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tiny() -> ViewerScene {
        ViewerScene {
            title: "t</script>".into(),
            look_at: [0.0; 3],
            noise_free: vec![],
            true_geometry: vec![],
            sphere_centres: vec![[0.5, 0.0, 0.5]],
            sphere_radii: vec![0.03],
            sphere_sigma: vec![0.02],
            sigma_min: 0.02,
            sigma_max: 0.02,
            robot: ViewerRobot { links: vec![ViewerLink { name: "a".into(), spheres: vec![[0.0, 0.0, 0.0, 0.1]] }] },
            paths: vec![ViewerPath {
                name: "p".into(),
                short: "p".into(),
                color: "#f00".into(),
                poses: vec![vec![[0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]]],
                state_risk: vec![0.0],
                waypoint_bound: None,
                waypoint_state: None,
                sphere_risk: vec![0.0],
                tip: vec![[0.0; 3]],
                mc_risk: None,
                ci95: None,
                bound: None,
                length_rad: 0.0,
            }],
            selected: 0,
            bound_color: "#9467bd".into(),
            play_s: 5.0,
        }
    }

    #[test]
    fn page_embeds_everything_once_and_escapes_closing_tags() {
        let html = viewer_html(&tiny()).unwrap();
        assert!(!html.contains("/*__DATA__*/") && !html.contains("/*__THREE__*/") && !html.contains("/*__ORBIT__*/"));
        // Only the page's own script elements close: the data's "</script>" was escaped.
        assert_eq!(html.matches("</script>").count(), TEMPLATE.matches("</script>").count());
        assert!(html.contains("t<\\/script>"));
        // The data block parses back to the scene.
        let start = html.find("id=\"ssdf-data\">").unwrap() + "id=\"ssdf-data\">".len();
        let end = start + html[start..].find("</script>").unwrap();
        let back: ViewerScene = serde_json::from_str(&html[start..end].replace("<\\/", "</")).unwrap();
        assert_eq!(back, tiny());
        assert!(html.len() > THREE.len());
    }

    #[test]
    fn empty_paths_are_an_error() {
        let mut s = tiny();
        s.paths.clear();
        assert!(viewer_html(&s).is_err());
    }
}
