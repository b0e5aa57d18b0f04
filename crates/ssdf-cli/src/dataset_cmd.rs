//! `ssdf dataset`: generate the stochastic SDF's training data (§V-A).

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use ssdf_model::{Dataset, DatasetSettings};

use crate::robot_cmd::RobotArgs;

/// Arguments of `ssdf dataset`. Defaults are the paper's sizes.
///
/// Example: ssdf dataset --out data/fetch            (paper sizes, ~2.5 M rows)
///          ssdf dataset --configs 20 --random 50 --out /tmp/tiny
///          ssdf dataset --focus-configs focus/paths/*.json --out data/focus   (80 % of the
///          configurations around those paths' waypoints; scripts/focus-paths.sh makes them)
#[derive(Args)]
#[command(verbatim_doc_comment)]
pub struct DatasetArgs {
    #[command(flatten)]
    robot: RobotArgs,
    /// Output folder; the dataset is written to DIR/dataset.ssdfd (metadata in its header and
    /// in DIR/dataset.json).
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// |Q|: random configurations.
    #[arg(long, default_value_t = 3000)]
    configs: usize,
    /// The box the uniform points are drawn in, X0,Y0,Z0,X1,Y1,Z1 (m, base frame; default: the
    /// paper's box for the built-in Fetch, a URDF robot's reach plus 0.3 m otherwise).
    #[arg(long, value_name = "X0,Y0,Z0,X1,Y1,Z1", value_parser = parse_box, allow_hyphen_values = true)]
    workspace: Option<[f64; 6]>,
    /// |P_R|: uniform workspace points per configuration.
    #[arg(long, default_value_t = 500)]
    random: usize,
    /// |P_N|/K: near points per link.
    #[arg(long, default_value_t = 10)]
    near: usize,
    /// How far outside a link's surface near points lie at most (m).
    #[arg(long, default_value_t = 0.03, allow_hyphen_values = true)]
    near_margin: f64,
    /// Draw near points about uniformly in their distance to the surface (instead of uniformly
    /// in a ball around a link shape, which favours the far end of a wide margin).
    #[arg(long)]
    near_uniform_in_distance: bool,
    /// Near points for one link instead of --near, as LINK=N (repeatable), e.g.
    /// --near-link gripper_link=300; LINK must be one of the robot's distance links.
    #[arg(long, value_name = "LINK=N", value_parser = parse_link_count)]
    near_link: Vec<(String, usize)>,
    /// |P_I|/K: inside points per link.
    #[arg(long, default_value_t = 20)]
    inside: usize,
    /// |NS|: noisy samples per distance (the paper: 50). Only their mean and variance are
    /// stored; above 256 those two are drawn from their exact joint law, so a large |NS| (less
    /// label noise: the mean's is σ/√|NS|) costs nothing extra.
    #[arg(long, default_value_t = 50)]
    noisy: usize,
    /// σ of the distance noise (m).
    #[arg(long, default_value_t = 0.02, allow_hyphen_values = true)]
    sigma: f64,
    /// RNG seed.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Task focus (one or more files, e.g. a shell glob): draw --focus-fraction of the configurations around the
    /// configurations in these JSON files instead of uniformly — path files of `ssdf plan`
    /// (their "waypoints" and "candidate"), or {"joint_names": [...], "configurations": [[...]]},
    /// or a plain array of configurations. For a model most accurate where a planner asks on
    /// a family of problems; use problems other than the ones it will be measured on.
    #[arg(long, value_name = "FILE", num_args = 1..)]
    focus_configs: Vec<PathBuf>,
    /// Fraction of the configurations drawn around a focus configuration (the rest uniform).
    #[arg(long, default_value_t = 0.8)]
    focus_fraction: f64,
    /// Jitter around a focus configuration, per joint, as a fraction of the joint's range.
    #[arg(long, default_value_t = 0.03)]
    focus_jitter: f64,
}

/// Reads focus configurations from `files` (see `--focus-configs`), checking joint names when
/// a file names them.
fn read_focus(files: &[PathBuf], joint_names: &[&str]) -> Result<Vec<Vec<f64>>> {
    let mut out = Vec::new();
    for f in files {
        let text =
            std::fs::read_to_string(f).with_context(|| format!("--focus-configs: cannot read {}", f.display()))?;
        let v: serde_json::Value = serde_json::from_str(&text)
            .with_context(|| format!("--focus-configs: {} is not valid JSON", f.display()))?;
        if let Some(names) = v.get("joint_names") {
            let names: Vec<String> = serde_json::from_value(names.clone())
                .with_context(|| format!("--focus-configs: {}: \"joint_names\" is not a list of names", f.display()))?;
            if names != joint_names {
                anyhow::bail!(
                    "--focus-configs: {}: joint_names {:?} do not match the robot's planning group {:?}",
                    f.display(),
                    names,
                    joint_names
                );
            }
        }
        let lists: Vec<&serde_json::Value> = if v.is_array() {
            vec![&v]
        } else {
            ["configurations", "waypoints", "candidate"].iter().filter_map(|k| v.get(*k)).collect()
        };
        if lists.is_empty() {
            anyhow::bail!(
                "--focus-configs: {}: expected an array of configurations or an object with \"configurations\" or \"waypoints\"",
                f.display()
            );
        }
        for l in lists {
            let qs: Vec<Vec<f64>> = serde_json::from_value(l.clone()).with_context(|| {
                format!("--focus-configs: {}: configurations must be arrays of numbers", f.display())
            })?;
            for (i, q) in qs.iter().enumerate() {
                if q.len() != joint_names.len() {
                    anyhow::bail!(
                        "--focus-configs: {}: configuration {i} has {} values, the planning group has {} joints",
                        f.display(),
                        q.len(),
                        joint_names.len()
                    );
                }
            }
            out.extend(qs);
        }
    }
    Ok(out)
}

/// Parses `LINK=N` for `--near-link`.
fn parse_link_count(s: &str) -> std::result::Result<(String, usize), String> {
    parse_link_value(s, "N", "a non-negative whole number")
}

/// Parses `LINK=VALUE` (`--near-link`, `ssdf train --link-weight`); `placeholder` and `kind`
/// name the value in errors.
pub(crate) fn parse_link_value<T: std::str::FromStr>(
    s: &str,
    placeholder: &str,
    kind: &str,
) -> std::result::Result<(String, T), String> {
    let (name, v) = s.split_once('=').ok_or_else(|| format!("expected LINK={placeholder}, got '{s}'"))?;
    let v: T = v.trim().parse().map_err(|_| format!("'{v}' in '{s}' is not {kind}"))?;
    if name.trim().is_empty() {
        return Err(format!("no link name in '{s}'"));
    }
    Ok((name.trim().to_string(), v))
}

/// `X0,Y0,Z0,X1,Y1,Z1` → a box with finite corners, min < max on every axis.
fn parse_box(text: &str) -> std::result::Result<[f64; 6], String> {
    let v: Vec<f64> = text
        .split(',')
        .map(|x| x.trim().parse::<f64>())
        .collect::<std::result::Result<_, _>>()
        .map_err(|e| e.to_string())?;
    match v[..] {
        [a, b, c, d, e, f] if v.iter().all(|x| x.is_finite() && x.abs() <= 1e3) && a < d && b < e && c < f => {
            Ok([a, b, c, d, e, f])
        }
        _ => Err(format!("'{text}': six finite numbers X0,Y0,Z0,X1,Y1,Z1 (|v| ≤ 1000 m) with min < max on each axis")),
    }
}

/// Runs `ssdf dataset`.
pub fn run(a: DatasetArgs) -> Result<()> {
    let model = a.robot.load()?;
    let mut settings = DatasetSettings {
        n_configs: a.configs,
        n_random: a.random,
        n_near_per_link: a.near,
        near_margin_m: a.near_margin,
        near_uniform_in_distance: a.near_uniform_in_distance,
        near_per_link_override: a.near_link.iter().cloned().collect(),
        n_inside_per_link: a.inside,
        n_noisy: a.noisy,
        sigma_m: a.sigma,
        seed: a.seed,
        focus_fraction: a.focus_fraction,
        focus_jitter: a.focus_jitter,
        ..Default::default()
    };
    if let Some(w) = &a.workspace {
        (settings.workspace_min_m, settings.workspace_max_m) = ([w[0], w[1], w[2]], [w[3], w[4], w[5]]);
    } else if a.robot.urdf.is_some() {
        // A URDF robot's uniform points fill its own reach (the built-in Fetch keeps the paper's box).
        (settings.workspace_min_m, settings.workspace_max_m) = ssdf_model::reach_box(&model, 2000, 0.3, a.seed);
    }
    eprintln!(
        "uniform points in [{:.2}, {:.2}] × [{:.2}, {:.2}] × [{:.2}, {:.2}] m (base frame)",
        settings.workspace_min_m[0],
        settings.workspace_max_m[0],
        settings.workspace_min_m[1],
        settings.workspace_max_m[1],
        settings.workspace_min_m[2],
        settings.workspace_max_m[2]
    );
    if !a.focus_configs.is_empty() {
        let names = model.group_joint_names();
        settings.focus_configurations = read_focus(&a.focus_configs, &names)?;
        if settings.focus_configurations.is_empty() {
            anyhow::bail!("--focus-configs: the files hold no configurations");
        }
        let files = &a.focus_configs;
        let source = if files.len() == 1 {
            files[0].display().to_string()
        } else {
            format!("{} files: {} … {}", files.len(), files[0].display(), files[files.len() - 1].display())
        };
        settings.focus = Some(ssdf_model::FocusRecord { source, ..Default::default() });
    }
    settings.validate()?;
    if a.out.exists() && !a.out.is_dir() {
        anyhow::bail!("--out: {} exists and is not a folder", a.out.display());
    }
    let bar = ProgressBar::new(settings.n_configs as u64);
    bar.set_style(
        ProgressStyle::with_template("{msg} [{bar:40}] {pos}/{len} configurations ({eta} left)")
            .expect("valid template")
            .progress_chars("=> "),
    );
    bar.set_message("dataset");
    let t0 = Instant::now();
    let ds = Dataset::generate(&model, &settings, &|done| bar.set_position(done as u64))?;
    bar.finish_and_clear();
    let secs = t0.elapsed().as_secs_f64();
    // Created only now, so a refused request (e.g. an unknown --near-link name, found by the
    // generator) leaves no empty folder behind.
    std::fs::create_dir_all(&a.out).with_context(|| format!("--out: cannot create {}", a.out.display()))?;
    let path = a.out.join("dataset.ssdfd");
    ds.write(&path)?;
    let meta = a.out.join("dataset.json");
    std::fs::write(&meta, serde_json::to_string_pretty(&ds.header)?)
        .with_context(|| format!("cannot write {}", meta.display()))?;
    let h = &ds.header;
    eprintln!(
        "wrote {} ({} rows, {} links) in {secs:.1} s ({:.0} rows/s); rows inside some link: {:.1} %; placement shortfall: {}",
        path.display(),
        h.n_rows,
        h.link_names.len(),
        h.n_rows as f64 / secs,
        100.0 * h.colliding_row_fraction,
        h.shortfall
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::parse_link_count;

    #[test]
    fn near_link_argument() {
        assert_eq!(parse_link_count("gripper_link=300"), Ok(("gripper_link".to_string(), 300)));
        for bad in ["gripper_link", "=3", "gripper_link=-1", "gripper_link=x"] {
            let e = parse_link_count(bad).unwrap_err();
            assert!(e.contains(bad) || e.contains("LINK=N"), "{bad}: {e}");
        }
    }
}
