//! `ssdf` — safe motion planning under sensing uncertainty (command line).
//!
//! This binary only parses arguments and formats output; the work lives in the library crates.

mod bench_cmd;
mod dataset_cmd;
mod demo_cmd;
mod model_cmd;
mod plan_cmd;
mod planner_args;
mod risk_cmd;
mod robot_cmd;
mod scene_cloud;
mod scene_cmd;
mod train_cmd;

use clap::{Parser, Subcommand};

/// ssdf: stochastic implicit neural signed distance functions for safe motion planning.
///
/// Exit status: 0 = done; 1 = an error (bad input: the message names it); 2 = bad arguments;
/// 3 = no valid result (`plan`: no path within the budget, the output file says why;
/// `scene check`: the start or the goal is in collision).
#[derive(Parser)]
#[command(name = "ssdf", version, about, propagate_version = true)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run one tabletop problem end to end: the uncertainty-unaware and the proposed plan, their
    /// Monte-Carlo risk, figures and a 3-D view (no downloads, no training: the shipped model).
    ///
    /// Example: ssdf demo --seed 0 --out demo-out
    #[command(verbatim_doc_comment)]
    Demo(demo_cmd::DemoArgs),
    /// Inspect a robot model: joints, planning group, geometry, FK and link distances.
    #[command(subcommand)]
    Robot(robot_cmd::RobotCommand),
    /// Generate, import (MotionBenchMaker), check and draw planning problems.
    #[command(subcommand)]
    Scene(scene_cmd::SceneCommand),
    /// Generate training data for the paper-architecture network (`ssdf train --arch paper`; the
    /// paper's sizes by default). The link-frame model draws its own points.
    ///
    /// Example: ssdf dataset --out data/fetch --seed 0
    ///          ssdf dataset --out data/tiny --configs 20 --random 50
    ///          ssdf dataset --out data/focus --focus-configs focus/paths/*.json
    #[command(verbatim_doc_comment)]
    Dataset(dataset_cmd::DatasetArgs),
    /// Train the stochastic SDF (negative ELBO, Adam), checkpointing every epoch: the link-frame
    /// model from the robot's geometry (default), or the paper's network on a dataset.
    ///
    /// Example: ssdf train --out models/mine                    (the link-frame model, built-in Fetch)
    ///          ssdf train --urdf panda.urdf --package-root panda --group fer_joint1,...,fer_joint7 --out models/panda
    ///          ssdf train --arch paper --data data/fetch --out models/mine --epochs 120 --lr 1e-3 --schedule cosine
    #[command(verbatim_doc_comment)]
    Train(train_cmd::TrainArgs),
    /// Plan: the proposed chance-constrained planner or the inflated RRT-Connect baseline.
    ///
    /// Example: ssdf plan --problem p.json --out path.json
    ///          ssdf plan --problem p.json --method inflated --inflation 0.2 --out base.json --json
    #[command(verbatim_doc_comment)]
    Plan(plan_cmd::PlanArgs),
    /// The paper's experiment: baselines and the proposed planner on a problem set.
    ///
    /// Example: ssdf bench --set paper --count 50 --out bench/
    ///          ssdf bench --set mbm-table-pick --count 10 --samples 5000 --out bench-mbm/
    ///          ssdf bench --set dir --problems my-problems/ --out bench-mine/
    #[command(verbatim_doc_comment)]
    Bench(bench_cmd::BenchArgs),
    /// Monte-Carlo collision risk of a planned path.
    ///
    /// Example: ssdf risk --problem p.json --path path.json --samples 20000 --json
    #[command(verbatim_doc_comment)]
    Risk(risk_cmd::RiskArgs),
    /// Query or evaluate a trained stochastic SDF.
    #[command(subcommand)]
    Model(model_cmd::ModelCommand),
}

/// Exit status of a command that ran correctly but has no valid result.
pub const EXIT_NO_RESULT: i32 = 3;

/// A command that ran to its end without a valid result (exit [`EXIT_NO_RESULT`]).
#[derive(Debug)]
pub struct NoResult(pub String);

impl std::fmt::Display for NoResult {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for NoResult {}

/// A reader that closed the pipe early (`ssdf robot info | head`): stop quietly, as Unix tools
/// do (status 141, as if killed by SIGPIPE), instead of panicking in `println!`.
fn quiet_on_broken_pipe() {
    let default = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        let payload = info.payload();
        let text = payload
            .downcast_ref::<String>()
            .map(String::as_str)
            .or_else(|| payload.downcast_ref::<&str>().copied())
            .unwrap_or("");
        if text.contains("Broken pipe") {
            std::process::exit(141);
        }
        default(info);
    }));
}

fn main() {
    quiet_on_broken_pipe();
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Demo(args) => demo_cmd::run(args),
        Command::Robot(cmd) => robot_cmd::run(cmd),
        Command::Scene(cmd) => scene_cmd::run(cmd),
        Command::Dataset(args) => dataset_cmd::run(args),
        Command::Train(args) => train_cmd::run(args),
        Command::Model(cmd) => model_cmd::run(cmd),
        Command::Plan(args) => plan_cmd::run(args).and_then(|f| match f.status.as_str() {
            "solved" => Ok(()),
            status => Err(anyhow::Error::new(NoResult(format!(
                "no valid path: {status}{}",
                f.failure.as_ref().map(|r| format!(" ({r})")).unwrap_or_default()
            )))),
        }),
        Command::Risk(args) => risk_cmd::run(args),
        Command::Bench(args) => bench_cmd::run(args),
    };
    if let Err(e) = result {
        if let Some(no) = e.downcast_ref::<NoResult>() {
            eprintln!("no result: {no}");
            std::process::exit(EXIT_NO_RESULT);
        }
        eprintln!("error: {}", error_message(&e));
        std::process::exit(1);
    }
}

/// Refuses an output file path that is an existing folder, before any work (`flag` names the
/// option).
pub fn check_out_file(flag: &str, path: &std::path::Path) -> anyhow::Result<()> {
    if path.is_dir() {
        anyhow::bail!("{flag} {}: is a folder; give a file name", path.display());
    }
    Ok(())
}

/// `v` with `decimals` decimals, without the sign of a value that rounds to zero ("0.00", not
/// "-0.00").
pub fn fixed(v: f64, decimals: usize) -> String {
    let s = format!("{v:.decimals$}");
    match s.strip_prefix('-') {
        Some(rest) if rest.chars().all(|c| c == '0' || c == '.') => rest.to_string(),
        _ => s,
    }
}

/// `text` with every number written in more than 16 digits (`1e300` printed in full, 2⁶⁴ − 1)
/// in scientific notation: a message stays one readable line whatever the input's numbers.
fn shorten_numbers(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    let mut run = String::new();
    let flush = |run: &mut String, out: &mut String| {
        let digits = run.chars().filter(char::is_ascii_digit).count();
        match run.parse::<f64>() {
            Ok(v) if digits > 16 => out.push_str(&format!("{v:e}")),
            _ => out.push_str(run),
        }
        run.clear();
    };
    for c in text.chars() {
        if c.is_ascii_digit() || (c == '.' && !run.is_empty()) || (c == '-' && run.is_empty()) {
            run.push(c);
        } else {
            flush(&mut run, &mut out);
            out.push(c);
        }
    }
    flush(&mut run, &mut out);
    out
}

/// The error and its causes joined by ": ", leaving out a cause whose text the message already
/// holds (the library errors print their I/O cause themselves: "FILE: No such file…"); long
/// numbers in scientific notation ([`shorten_numbers`]).
fn error_message(e: &anyhow::Error) -> String {
    let mut message = String::new();
    for cause in e.chain() {
        let text = cause.to_string();
        if message.contains(&text) {
            continue;
        }
        if !message.is_empty() {
            message.push_str(": ");
        }
        message.push_str(&text);
    }
    shorten_numbers(&message)
}

#[cfg(test)]
mod tests {
    use super::{error_message, shorten_numbers};

    #[test]
    fn values_rounding_to_zero_have_no_sign() {
        assert_eq!(super::fixed(-0.00001, 2), "0.00");
        assert_eq!(super::fixed(-0.0, 4), "0.0000");
        assert_eq!(super::fixed(-0.006, 2), "-0.01");
        assert_eq!(super::fixed(1.25, 1), "1.2");
    }

    #[test]
    fn long_numbers_are_shortened() {
        let long = format!("{}", 1e300);
        assert!(long.len() > 300);
        assert_eq!(
            shorten_numbers(&format!("--risk must be in (0, 1), got {long}")),
            "--risk must be in (0, 1), got 1e300"
        );
        assert_eq!(shorten_numbers("got 18446744073709551615 configs"), "got 1.8446744073709552e19 configs");
        // Short numbers, names and paths are left as they are.
        let plain = "p-1.json: field 'sensed_spheres[12].radius_m': must be in (0, 10] m, got -0.5";
        assert_eq!(shorten_numbers(plain), plain);
    }

    #[test]
    fn causes_are_not_repeated() {
        let io = std::io::Error::new(std::io::ErrorKind::NotFound, "No such file or directory (os error 2)");
        let e = anyhow::Error::new(ssdf_scene::SceneError::Io { path: "p.json".into(), source: io });
        assert_eq!(error_message(&e), "p.json: No such file or directory (os error 2)");
        let e = e.context("--problem");
        assert_eq!(error_message(&e), "--problem: p.json: No such file or directory (os error 2)");
    }
}
