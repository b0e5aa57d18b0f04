//! `ssdf train`: train the stochastic SDF (§IV-A, §V-A): the link-frame model from the
//! robot's own geometry, or the paper's network on a dataset of `ssdf dataset`.

use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use ssdf_model::{Dataset, LinkFrameSettings, LinkFrameTrainer, LrSchedule, TrainSettings, Trainer};

use crate::robot_cmd::RobotArgs;

/// Arguments of `ssdf train`.
///
/// Example: ssdf train --out models/fetch                 (the link-frame model, ~15 min on 2 cores)
///          ssdf train --urdf panda.urdf --package-root . --out models/panda
///          ssdf train --out models/fetch --resume --epochs 16
///          ssdf train --arch paper --data data/fetch --out models/fetch-paper --epochs 500
///          ssdf train --data data/focus --out models/ft --init-from models/fetch-paper --link-weight gripper_link=4
///          ssdf train --data data/focus --out models/ft --init-from models/fetch-paper --far-weight 0.1 --far-distance 0.2
#[derive(Args)]
#[command(verbatim_doc_comment)]
pub struct TrainArgs {
    /// Architecture: link-frame (one small network per link on the point in the link's frame,
    /// the exact kinematics in front; trains from the robot's geometry, no dataset) or paper
    /// (the paper's network on (q, x), trained on --data). Default: paper with --data,
    /// link-frame otherwise.
    #[arg(long, value_parser = ["link-frame", "paper"])]
    arch: Option<String>,
    #[command(flatten)]
    robot: RobotArgs,
    /// Link-frame: the distance links, comma-separated (default: the robot's distance links —
    /// the built-in Fetch's 11, or every link of a URDF with collision geometry that the
    /// planning group moves).
    #[arg(long, value_name = "L1,L2,...", value_delimiter = ',')]
    links: Option<Vec<String>>,
    /// Link-frame: training points per link.
    #[arg(long, value_name = "N")]
    rows_per_link: Option<usize>,
    /// Link-frame: hidden width of each link's network.
    #[arg(long)]
    hidden: Option<usize>,
    /// Link-frame: hidden layers of each link's network.
    #[arg(long)]
    depth: Option<usize>,
    /// Link-frame: Fourier octaves of the encoding.
    #[arg(long)]
    octaves: Option<usize>,
    /// Link-frame: |NS|, noisy distance samples per point.
    #[arg(long)]
    noisy: Option<usize>,
    /// Link-frame: σ of the distance noise (m).
    #[arg(long, allow_hyphen_values = true)]
    sigma: Option<f64>,
    /// Link-frame: radius of each link's training region around its centre (m); beyond it the
    /// model answers the distance to the link's enclosing sphere (a lower bound).
    #[arg(long, value_name = "M")]
    reach: Option<f64>,
    /// Paper: dataset folder written by `ssdf dataset` (or a .ssdfd file).
    #[arg(long, value_name = "DIR")]
    data: Option<PathBuf>,
    /// Model folder to write (weights, config, optimiser state, log; checkpointed every epoch).
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// Epochs (link-frame default 12; paper default 500, the paper's). With --resume: the new
    /// total.
    #[arg(long)]
    epochs: Option<usize>,
    /// Adam learning rate (link-frame default 2e-3, cosine-decayed per step; paper default 1e-4).
    #[arg(long)]
    lr: Option<f32>,
    /// Learning-rate schedule: constant (the paper) or cosine (decays to --final-lr).
    #[arg(long, default_value = "constant", value_parser = ["constant", "cosine"])]
    schedule: String,
    /// Final learning rate of the cosine schedule (link-frame default 2e-5, paper 1e-5).
    #[arg(long)]
    final_lr: Option<f32>,
    /// Batch size (default 512).
    #[arg(long)]
    batch: Option<usize>,
    /// Seed for initialisation and shuffling.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Continue the run saved in --out.
    #[arg(long)]
    resume: bool,
    /// Start a new run from the weights of another model folder (fine-tuning on new data;
    /// the optimiser starts fresh).
    #[arg(long, value_name = "DIR", conflicts_with = "resume")]
    init_from: Option<PathBuf>,
    /// Loss weight of one link instead of 1, as LINK=W (repeatable), e.g. --link-weight
    /// gripper_link=4: moves the network's capacity towards that link (the paper weights every
    /// link alike); recorded in config.json. LINK must be one of the dataset's links.
    #[arg(long, value_name = "LINK=W", value_parser = parse_link_weight, conflicts_with = "resume")]
    link_weight: Vec<(String, f32)>,
    /// Loss weight of the (point, link) terms farther than --far-distance from their link
    /// (inside or outside), instead of 1: below 1 moves the network's capacity to where the
    /// planner's risk tails are decided; recorded in config.json.
    #[arg(long, value_name = "W", conflicts_with = "resume")]
    far_weight: Option<f32>,
    /// The distance (m) beyond which --far-weight applies.
    #[arg(long, value_name = "M", default_value_t = 0.2, requires = "far_weight")]
    far_distance: f32,
}

/// Parses `LINK=W` for `--link-weight`.
fn parse_link_weight(s: &str) -> std::result::Result<(String, f32), String> {
    crate::dataset_cmd::parse_link_value(s, "W", "a number")
}

/// Resolves a dataset argument (folder or file).
pub fn dataset_path(p: &std::path::Path) -> PathBuf {
    if p.is_dir() {
        p.join("dataset.ssdfd")
    } else {
        p.to_path_buf()
    }
}

/// Runs `ssdf train`.
pub fn run(a: TrainArgs) -> Result<()> {
    let arch = a.arch.clone().unwrap_or_else(|| if a.data.is_some() { "paper" } else { "link-frame" }.into());
    if arch == "link-frame" {
        return run_link_frame(a);
    }
    for (given, flag) in [
        (a.links.is_some(), "--links"),
        (a.rows_per_link.is_some(), "--rows-per-link"),
        (a.hidden.is_some(), "--hidden"),
        (a.depth.is_some(), "--depth"),
        (a.octaves.is_some(), "--octaves"),
        (a.noisy.is_some(), "--noisy"),
        (a.sigma.is_some(), "--sigma"),
        (a.reach.is_some(), "--reach"),
    ] {
        if given {
            bail!("{flag} is a link-frame setting; the paper's network takes its data from --data (`ssdf dataset`)");
        }
    }
    let Some(data) = &a.data else {
        bail!("--arch paper trains on a dataset: pass --data DIR (written by `ssdf dataset`)");
    };
    let path = dataset_path(data);
    let epochs = a.epochs.unwrap_or(500);
    let ds = Dataset::read(&path).context("--data")?;
    let mut trainer = if a.resume {
        Trainer::resume(&a.out, &ds, Some(epochs)).context("--resume")?
    } else {
        if a.out.join("config.json").exists() {
            bail!(
                "--out {} already holds a model; pass --resume to continue it or choose another folder",
                a.out.display()
            );
        }
        let schedule = if a.schedule == "cosine" { LrSchedule::Cosine } else { LrSchedule::Constant };
        let settings = TrainSettings {
            epochs,
            learning_rate: a.lr.unwrap_or(1e-4),
            schedule,
            final_learning_rate: a.final_lr.unwrap_or(1e-5),
            batch_size: a.batch.unwrap_or(512),
            seed: a.seed,
            link_loss_weights: a.link_weight.iter().cloned().collect(),
            far_loss: a.far_weight.map(|weight| ssdf_model::train::FarLoss { distance_m: a.far_distance, weight }),
            ..Default::default()
        };
        let mut t = Trainer::new(&ds, &path, settings).context("ssdf train")?;
        if let Some(init) = &a.init_from {
            let m = ssdf_model::NeuralSdf::load(init).with_context(|| format!("--init-from {}", init.display()))?;
            if m.config.joint_names != ds.header.joint_names || m.config.link_names != ds.header.link_names {
                bail!("--init-from {}: trained for other joints/links than the dataset's", init.display());
            }
            let Some(net) = m.paper_net() else {
                bail!("--init-from {}: a link-frame model; --init-from takes a paper-architecture one", init.display());
            };
            t.set_initial_weights(net.clone());
        }
        t
    };
    eprintln!(
        "training on {} ({} train / {} validation rows, {} parameters), epochs {}..={}",
        path.display(),
        trainer.n_train(),
        trainer.n_val(),
        trainer.net.parameter_count(),
        trainer.epochs_done() + 1,
        trainer.epochs_total()
    );
    let bar = ProgressBar::new(trainer.n_train() as u64);
    bar.set_style(
        ProgressStyle::with_template("epoch {prefix} [{bar:30}] {percent:>3}% loss {msg} ({eta} left in epoch)")
            .expect("valid template")
            .progress_chars("=> "),
    );
    while trainer.epochs_done() < trainer.epochs_total() {
        bar.set_prefix(format!("{}/{}", trainer.epochs_done() + 1, trainer.epochs_total()));
        bar.set_position(0);
        let r = trainer.run_epoch(&ds, &|done, _total, loss| {
            bar.set_position(done as u64);
            bar.set_message(format!("{loss:.4}"));
        });
        if !(r.train_loss.is_finite() && r.val_loss.is_finite()) {
            bar.finish_and_clear();
            let kept = if trainer.epochs_done() > 1 {
                format!("the last good checkpoint (epoch {}) is kept in {}", trainer.epochs_done() - 1, a.out.display())
            } else {
                "nothing was written".to_string()
            };
            bail!(
                "epoch {}: the loss is not finite (train {}, validation {}): training diverged (try a smaller --lr); {kept}",
                r.epoch,
                r.train_loss,
                r.val_loss
            );
        }
        trainer.save(&a.out)?;
        plot_loss(&a.out.join("loss.png"), &trainer.history)?;
        let line = format!(
            "epoch {:>4}: lr {:.2e}  train {:.4}  val {:.4}  |μ−d| {:.2} mm  |σ−σ*| {:.2} mm  {:.0} rows/s  {:.1} s",
            r.epoch,
            r.learning_rate,
            r.train_loss,
            r.val_loss,
            1e3 * r.val_mean_mae_m,
            1e3 * r.val_std_mae_m,
            r.rows_per_s,
            r.time_s
        );
        if bar.is_hidden() {
            eprintln!("{line}");
        } else {
            bar.println(line);
        }
    }
    bar.finish_and_clear();
    eprintln!("model written to {}", a.out.display());
    Ok(())
}

/// `ssdf train --arch link-frame`.
fn run_link_frame(a: TrainArgs) -> Result<()> {
    if a.data.is_some() {
        bail!("--data is the paper architecture's dataset; the link-frame model draws its points from the robot's geometry (drop --data, or pass --arch paper)");
    }
    if a.init_from.is_some() || !a.link_weight.is_empty() || a.far_weight.is_some() || a.schedule != "constant" {
        bail!("--init-from, --link-weight, --far-weight and --schedule are paper-architecture settings");
    }
    let mut robot = a.robot.load()?;
    if let Some(links) = &a.links {
        robot = robot.with_distance_links(links).context("--links")?;
    } else if a.robot.urdf.is_some() {
        let moved: Vec<String> = (0..robot.links().len())
            .filter(|&l| !robot.links()[l].shapes.is_empty() && robot.moved_by_group(l))
            .map(|l| robot.links()[l].name.clone())
            .collect();
        if moved.is_empty() {
            bail!("the planning group moves no link with collision geometry: nothing to learn (check --group)");
        }
        robot = robot.with_distance_links(&moved)?;
    }
    let started = std::time::Instant::now();
    let mut trainer = if a.resume {
        LinkFrameTrainer::resume(&a.out, &robot, a.epochs).context("--resume")?
    } else {
        if a.out.join("config.json").exists() {
            bail!(
                "--out {} already holds a model; pass --resume to continue it or choose another folder",
                a.out.display()
            );
        }
        let d = LinkFrameSettings::default();
        let settings = LinkFrameSettings {
            hidden: a.hidden.unwrap_or(d.hidden),
            depth: a.depth.unwrap_or(d.depth),
            octaves: a.octaves.unwrap_or(d.octaves),
            reach_m: a.reach.unwrap_or(d.reach_m),
            rows_per_link: a.rows_per_link.unwrap_or(d.rows_per_link),
            n_noisy: a.noisy.unwrap_or(d.n_noisy),
            sigma_m: a.sigma.unwrap_or(d.sigma_m),
            epochs: a.epochs.unwrap_or(d.epochs),
            batch_size: a.batch.unwrap_or(d.batch_size),
            learning_rate: a.lr.unwrap_or(d.learning_rate),
            final_learning_rate: a.final_lr.unwrap_or(d.final_learning_rate),
            seed: a.seed,
            ..d
        };
        eprintln!("drawing {} points per link for {} links …", settings.rows_per_link, robot.distance_links().len());
        LinkFrameTrainer::new(&robot, settings).context("ssdf train")?
    };
    eprintln!(
        "link-frame model of '{}': {} links, {} training points, {} parameters, epochs {}..={} (data ready in {:.1} s)",
        robot.name(),
        robot.distance_links().len(),
        trainer.n_train(),
        trainer.parameter_count(),
        trainer.epochs_done() + 1,
        trainer.epochs_total(),
        started.elapsed().as_secs_f64()
    );
    let bar = ProgressBar::new(trainer.n_train() as u64);
    bar.set_style(
        ProgressStyle::with_template("epoch {prefix} [{bar:30}] {percent:>3}% ({eta} left in epoch)")
            .expect("valid template")
            .progress_chars("=> "),
    );
    let names: Vec<String> = robot.distance_links().iter().map(|&l| robot.links()[l].name.clone()).collect();
    while trainer.epochs_done() < trainer.epochs_total() {
        bar.set_prefix(format!("{}/{}", trainer.epochs_done() + 1, trainer.epochs_total()));
        bar.set_position(0);
        let r = trainer.run_epoch(&|done, _| bar.set_position(done as u64));
        if !(r.train_loss.is_finite() && r.val_loss.is_finite()) {
            bar.finish_and_clear();
            bail!(
                "epoch {}: the loss is not finite (train {}, validation {}): training diverged (try a smaller --lr); \
                 the last good checkpoint, if any, is kept in {}",
                r.epoch,
                r.train_loss,
                r.val_loss,
                a.out.display()
            );
        }
        trainer.save(&a.out)?;
        plot_loss(&a.out.join("loss.png"), &trainer.history)?;
        let per_link = trainer.validate();
        let (worst, w) =
            per_link.iter().enumerate().fold((0, 0.0f64), |acc, (k, v)| if v.1 > acc.1 { (k, v.1) } else { acc });
        let line = format!(
            "epoch {:>3}: lr {:.2e}  train {:.4}  val {:.4}  |μ−d| {:.3} mm (worst {} {:.3} mm)  |σ−σ*| {:.3} mm  {:.0} points/s  {:.1} s",
            r.epoch,
            r.learning_rate,
            r.train_loss,
            r.val_loss,
            1e3 * r.val_mean_mae_m,
            names[worst],
            1e3 * w,
            1e3 * r.val_std_mae_m,
            r.rows_per_s,
            r.time_s
        );
        if bar.is_hidden() {
            eprintln!("{line}");
        } else {
            bar.println(line);
        }
    }
    bar.finish_and_clear();
    eprintln!("model written to {} ({:.1} s in all)", a.out.display(), started.elapsed().as_secs_f64());
    Ok(())
}

/// Draws the loss curve (train and validation negative ELBO per epoch) and the validation errors.
pub fn plot_loss(path: &std::path::Path, history: &[ssdf_model::EpochReport]) -> Result<()> {
    use ssdf_viz::{plot_panels, Panel, Series, BLUE, GREEN, ORANGE, RED};
    if history.is_empty() {
        return Ok(());
    }
    let pts = |f: &dyn Fn(&ssdf_model::EpochReport) -> f64| -> Vec<(f64, f64)> {
        history.iter().map(|r| (r.epoch as f64, f(r))).collect()
    };
    let panels = [
        Panel {
            title: "negative ELBO (paper: per row, summed over links; link-frame: per point, mean of the links)".into(),
            x_label: "epoch".into(),
            y_label: "loss (nats)".into(),
            series: vec![
                Series { label: "train".into(), points: pts(&|r| r.train_loss), color: BLUE, dashed: false },
                Series { label: "validation".into(), points: pts(&|r| r.val_loss), color: ORANGE, dashed: false },
            ],
        },
        Panel {
            title: "validation error (all links)".into(),
            x_label: "epoch".into(),
            y_label: "mean absolute error (mm)".into(),
            series: vec![
                Series {
                    label: "|μ − d|".into(),
                    points: pts(&|r| 1e3 * r.val_mean_mae_m),
                    color: GREEN,
                    dashed: false,
                },
                Series {
                    label: "|σ − σ*|".into(), points: pts(&|r| 1e3 * r.val_std_mae_m), color: RED, dashed: false
                },
            ],
        },
    ];
    plot_panels(path, &panels, 2, 1200, 450)?;
    Ok(())
}
