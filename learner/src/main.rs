//! `forshield`: train, solve and run the thesis's experiments.

use std::path::PathBuf;

use clap::{Parser, Subcommand};
use forshield_learner::safety::Method;
use forshield_learner::solve::{Search, SolveOptions};
use forshield_learner::train::{Config, TrainOptions};
use forshield_learner::{experiment, figures, solve, train, Error, World};

#[derive(Parser)]
#[command(
    name = "forshield",
    version,
    about = "Shielded RL planner for the fire-fighting drone: train, solve, experiment"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Train an actor-critic planner with a shield method; writes DIR/result.json.
    Train {
        scenario: PathBuf,
        #[arg(long, value_enum)]
        method: Method,
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Output directory (result.json, checkpoint.safetensors, curve.csv).
        #[arg(long, default_value = "runs/latest")]
        out: PathBuf,
        #[arg(long, value_enum, default_value_t = Config::Default)]
        config: Config,
        /// Wall-clock training budget in minutes.
        #[arg(long, default_value_t = 10.0)]
        minutes: f64,
        /// Stop early once the greedy planner is within this fraction of the optimum.
        #[arg(long, default_value_t = 0.0)]
        target_gap: f64,
        /// Table to use instead of the one found for the scenario's spec.
        #[arg(long)]
        table: Option<PathBuf>,
        /// No progress bar.
        #[arg(long)]
        quiet: bool,
        /// Override the configuration's entropy bonus.
        #[arg(long)]
        entropy: Option<f64>,
        /// Override the discount per environment period (0 < gamma <= 1).
        #[arg(long)]
        gamma: Option<f64>,
        /// Override the configuration's number of parallel environments.
        #[arg(long)]
        envs: Option<usize>,
        /// Stop after this many updates (a reproducible budget).
        #[arg(long)]
        updates: Option<u64>,
        /// Override the rollout length per update (n-step / GAE horizon).
        #[arg(long)]
        steps: Option<usize>,
        /// Override the GAE lambda (0..=1).
        #[arg(long)]
        lambda: Option<f64>,
        /// Override the actor's learning rate.
        #[arg(long)]
        lr_actor: Option<f64>,
        /// Entropy coefficient reached after --entropy-decay updates (linear).
        #[arg(long)]
        entropy_final: Option<f64>,
        #[arg(long, default_value_t = 0)]
        entropy_decay: u64,
        /// Override the shaping weight (0: none).
        #[arg(long)]
        shaping: Option<f64>,
        /// peri: recompute the tube at every query (the thesis's peri)
        /// instead of once per displacement and run.
        #[arg(long)]
        no_peri_cache: bool,
    },
    /// The exact optimal safe plan and its mission time.
    Solve {
        scenario: PathBuf,
        #[arg(long)]
        json: bool,
        #[arg(long, value_enum, default_value_t = Search::Auto)]
        search: Search,
        #[arg(long)]
        table: Option<PathBuf>,
    },
    /// Scenarios x methods x seeds; writes docs/RESULTS.md.
    Experiment {
        /// Scenario files (default: scenarios/scenario1..5.toml).
        #[arg(long, num_args = 1..)]
        scenarios: Vec<PathBuf>,
        #[arg(long, value_enum, num_args = 1.., default_values_t = vec![Method::Fsh, Method::Peri, Method::Post, Method::Line, Method::Sim, Method::None])]
        methods: Vec<Method>,
        #[arg(long, num_args = 1.., default_values_t = vec![0u64])]
        seeds: Vec<u64>,
        /// Training budget per run, minutes.
        #[arg(long, default_value_t = 10.0)]
        minutes: f64,
        #[arg(long, value_enum, default_value_t = Config::Default)]
        config: Config,
        /// Where runs are written.
        #[arg(long, default_value = "runs")]
        runs: PathBuf,
        /// The report.
        #[arg(long, default_value = "docs/RESULTS.md")]
        report: PathBuf,
        #[arg(long)]
        table: Option<PathBuf>,
    },
    /// The result tables of existing runs, spliced into the report between
    /// its generated-section markers; then its figures.
    Report {
        /// Run directories (each holding `*/result.json`, or a `result.json`).
        #[arg(long, num_args = 1.., required = true)]
        runs: Vec<PathBuf>,
        #[arg(long, default_value = "docs/RESULTS.md")]
        report: PathBuf,
        #[arg(long, default_value = "scenarios")]
        scenarios: PathBuf,
    },
    /// SVG figures (learning curves, best plan) for existing runs, written to
    /// `figures/` next to the report; updates the report's Figures section.
    Figures {
        /// Run directories (each holding `*/result.json`, or a `result.json`).
        #[arg(long, num_args = 1.., required = true)]
        runs: Vec<PathBuf>,
        /// The report; figures go to its directory's `figures/`.
        #[arg(long, default_value = "docs/RESULTS.md")]
        report: PathBuf,
        /// Where the scenario files are (`<name>.toml`, for the plan maps).
        #[arg(long, default_value = "scenarios")]
        scenarios: PathBuf,
    },
}

fn run(cli: Cli) -> Result<(), Error> {
    match cli.command {
        Command::Solve {
            scenario,
            json,
            search,
            table,
        } => {
            let world = World::load(&scenario, table.as_deref())?;
            let sol = solve::solve(
                &world,
                &SolveOptions {
                    search,
                    ..Default::default()
                },
            );
            if json {
                println!(
                    "{}",
                    serde_json::to_string_pretty(&sol).map_err(|e| Error::Other(e.to_string()))?
                );
            } else {
                print!("{}", solve::render(&world, &sol));
            }
            Ok(())
        }
        Command::Train {
            scenario,
            method,
            seed,
            out,
            config,
            minutes,
            target_gap,
            table,
            quiet,
            entropy,
            gamma,
            envs,
            updates,
            no_peri_cache,
            steps,
            lambda,
            lr_actor,
            entropy_final,
            entropy_decay,
            shaping,
        } => {
            let world = World::load(&scenario, table.as_deref())?;
            let mut hyper = forshield_learner::train::Hyper::for_config(config, method);
            if let Some(e) = entropy {
                hyper.entropy = e;
            }
            if let Some(g) = gamma {
                if !(g > 0.0 && g <= 1.0) {
                    return Err(Error::Input("--gamma must be in (0, 1]".into()));
                }
                hyper.gamma = g;
            }
            if let Some(n) = envs {
                if n == 0 {
                    return Err(Error::Input("--envs must be positive".into()));
                }
                hyper.n_envs = n;
            }
            if let Some(n) = steps {
                if n == 0 {
                    return Err(Error::Input("--steps must be positive".into()));
                }
                hyper.n_steps = n;
            }
            if let Some(l) = lambda {
                if !(0.0..=1.0).contains(&l) {
                    return Err(Error::Input("--lambda must be in [0, 1]".into()));
                }
                hyper.lambda = l;
            }
            if let Some(lr) = lr_actor {
                if !(lr > 0.0 && lr.is_finite()) {
                    return Err(Error::Input("--lr-actor must be positive".into()));
                }
                hyper.lr_actor = lr;
            }
            if entropy_final.is_some() {
                hyper.entropy_final = entropy_final;
                hyper.entropy_decay_updates = entropy_decay;
            }
            if let Some(w) = shaping {
                hyper.shaping = w;
            }
            let opts = TrainOptions {
                hyper: Some(hyper),
                max_updates: updates,
                method,
                seed,
                config,
                minutes,
                target_gap,
                progress: !quiet,
                peri_cache: !no_peri_cache,
            };
            let result = train::train_and_write(&world, &opts, &out)?;
            println!(
                "{}: method {} seed {}: mission time {} (optimum {}), {:.1} s training, {:.2} s verification ({} verifications, {} unsafe, {} tubes computed in {:.2} s), {} unsafe trajectories; wrote {}",
                result.scenario,
                result.method,
                result.seed,
                result.mission_time.map_or("none".into(), |t| format!("{t:.2} s")),
                result.optimal_mission_time.map_or("none".into(), |t| format!("{t:.2} s")),
                result.training_seconds,
                result.verification_seconds,
                result.total_verifications,
                result.unsafe_verifications,
                result.tube_computations,
                result.tube_seconds,
                result.unsafe_trajectories,
                out.join("result.json").display()
            );
            Ok(())
        }
        Command::Experiment {
            scenarios,
            methods,
            seeds,
            minutes,
            config,
            runs,
            report,
            table,
        } => {
            let scenarios = if scenarios.is_empty() {
                (1..=5)
                    .map(|i| PathBuf::from(format!("scenarios/scenario{i}.toml")))
                    .collect()
            } else {
                scenarios
            };
            let plan = experiment::Plan {
                scenarios,
                methods,
                seeds,
                minutes,
                config,
                runs,
                report,
                table,
            };
            experiment::run(&plan)
        }
        Command::Report {
            runs,
            report,
            scenarios,
        } => {
            let n = experiment::write_report(&runs, &report, &scenarios)?;
            eprintln!("{}: tables of {n} runs and their figures", report.display());
            Ok(())
        }
        Command::Figures {
            runs,
            report,
            scenarios,
        } => {
            let (figs, updated) = figures::regenerate(&runs, &report, &scenarios)?;
            let dir = report.parent().unwrap_or(std::path::Path::new(""));
            for f in &figs {
                eprintln!("wrote {}", dir.join(&f.link).display());
            }
            if updated {
                eprintln!("updated the Figures section of {}", report.display());
            } else {
                eprintln!(
                    "{} does not exist; its Figures section would be:",
                    report.display()
                );
                print!("{}", figures::markdown_section(&figs));
            }
            Ok(())
        }
    }
}

fn main() {
    let cli = Cli::parse();
    if let Err(e) = run(cli) {
        eprintln!("forshield: {e}");
        std::process::exit(e.exit_code());
    }
}
