//! `ssdf train`: train the stochastic SDF on a dataset (§IV-A, §V-A).

use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use ssdf_model::{Dataset, LrSchedule, TrainSettings, Trainer};

/// Arguments of `ssdf train`.
///
/// Example: ssdf train --data data/fetch --out models/fetch --epochs 500
///          ssdf train --data data/fetch --out models/fetch --resume --epochs 600
///          ssdf train --data data/focus --out models/ft --init-from models/fetch --link-weight gripper_link=4
///          ssdf train --data data/focus --out models/ft --init-from models/fetch --far-weight 0.1 --far-distance 0.2
#[derive(Args)]
pub struct TrainArgs {
    /// Dataset folder written by `ssdf dataset` (or a .ssdfd file).
    #[arg(long, value_name = "DIR")]
    data: PathBuf,
    /// Model folder to write (weights, config, optimiser state, log; checkpointed every epoch).
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// Epochs (the paper: 500). With --resume: the new total.
    #[arg(long, default_value_t = 500)]
    epochs: usize,
    /// Adam learning rate.
    #[arg(long, default_value_t = 1e-4)]
    lr: f32,
    /// Learning-rate schedule: constant (the paper) or cosine (decays to --final-lr).
    #[arg(long, default_value = "constant", value_parser = ["constant", "cosine"])]
    schedule: String,
    /// Final learning rate of the cosine schedule.
    #[arg(long, default_value_t = 1e-5)]
    final_lr: f32,
    /// Batch size.
    #[arg(long, default_value_t = 512)]
    batch: usize,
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
    let path = dataset_path(&a.data);
    let ds = Dataset::read(&path).context("--data")?;
    let mut trainer = if a.resume {
        Trainer::resume(&a.out, &ds, Some(a.epochs)).context("--resume")?
    } else {
        if a.out.join("config.json").exists() {
            bail!(
                "--out {} already holds a model; pass --resume to continue it or choose another folder",
                a.out.display()
            );
        }
        let schedule = if a.schedule == "cosine" { LrSchedule::Cosine } else { LrSchedule::Constant };
        let settings = TrainSettings {
            epochs: a.epochs,
            learning_rate: a.lr,
            schedule,
            final_learning_rate: a.final_lr,
            batch_size: a.batch,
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
            t.set_initial_weights(m.net);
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
            title: "negative ELBO per row (sum over links)".into(),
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
