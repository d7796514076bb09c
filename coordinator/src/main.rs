//! `hmas`: the command-line front end. Parse the arguments, call one library function per
//! command (`hmas_coordinator::commands`), report its error.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use anyhow::{anyhow, bail, Result};
use clap::{Parser, Subcommand};
use hmas_coordinator::backend::{ExecOptions, NatsOptions};
use hmas_coordinator::commands;
use hmas_coordinator::config::{default_text, RunConfig};
use hmas_coordinator::export::Format;
use hmas_coordinator::scheduler::VerifyPolicy;
use hmas_model::config::{EvaluatorKind, ScenarioKind};
use hmas_transport::nats::NatsAuth;

#[derive(Parser)]
#[command(
    name = "hmas",
    version,
    about = "Active air-suspension design for hub-motor EVs: 11-DOF model, LQR, GA"
)]
struct Cli {
    /// Accept values outside a passenger car's plausible ranges (refused by default: they are
    /// most often unit slips, e.g. mm for m).
    #[arg(long, global = true)]
    allow_implausible: bool,
    #[command(subcommand)]
    cmd: Option<Cmd>,
}

#[derive(Subcommand)]
enum Cmd {
    /// Print the complete default configuration (units and sources in comments), or with
    /// --config the complete file a partial one resolves to.
    Config {
        /// A (partial) configuration file: printed with every default it did not change.
        #[arg(long)]
        config: Option<PathBuf>,
    },
    /// Compare passive, Skyhook, LQR without GA (and LQR with --weights): Tables 3 and 4.
    Compare {
        /// Configuration file (TOML); it holds only what differs from the defaults [default: the
        /// embedded defaults].
        #[arg(long)]
        config: Option<PathBuf>,
        /// Default: both scenarios.
        #[arg(long, value_enum)]
        scenario: Option<Scenario>,
        /// Default: the config's evaluator on the random road; the bump is always time domain.
        #[arg(long, value_enum)]
        evaluator: Option<Kind>,
        /// A weights file {"q": [q_1..q_11], "r": [r_1..r_4]}, a run's best.json or a run directory.
        /// q weighs the outputs in the order zs_acc e1 e2 e3 e4 fd1 fd2 fd3 fd4 roll_acc pitch_acc;
        /// r the actuator forces F_u1..F_u4.
        #[arg(long)]
        weights: Option<PathBuf>,
        /// Print JSON (both scenarios as an array) instead of tables.
        #[arg(long)]
        json: bool,
    },
    /// The LQR design of a weights file: K (4×22, or 4×26 with an actuator bandwidth), X, the
    /// poles, the plant and Q_c, R_c, N_c.
    Gain {
        /// A weights file {"q": [q_1..q_11], "r": [r_1..r_4]}, a run's best.json or a run directory.
        /// q weighs the outputs in the order zs_acc e1 e2 e3 e4 fd1 fd2 fd3 fd4 roll_acc pitch_acc;
        /// r the actuator forces F_u1..F_u4.
        #[arg(long)]
        weights: PathBuf,
        /// Configuration file (TOML); it holds only what differs from the defaults [default: the
        /// embedded defaults].
        #[arg(long)]
        config: Option<PathBuf>,
        /// Output format.
        #[arg(long, value_enum, default_value = "json")]
        format: Format,
        /// Output file [default: stdout; required for npy and npz].
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Run the GA (the paper's 100 × 200 on the embedded defaults) with a local worker pool.
    Run(SearchArgs),
    /// Search the trade-off between the objectives of `[pareto]` (NSGA-II): the front of
    /// feasible non-dominated designs in DIR/front.json, figures and report.md.
    Pareto {
        #[command(flatten)]
        search: SearchArgs,
        /// Mark this GA run's best design (a run directory or a weights file) in the figures.
        #[arg(long, value_name = "DIR")]
        ga: Option<PathBuf>,
    },
    /// A gain schedule over speed: one robust GA per breakpoint (over the config's payloads),
    /// one robust gain over every breakpoint × payload, the checks at every breakpoint and
    /// midpoint, and DIR/schedule.json, schedule.m, schedule-k.npy, report.md. `hmas resume
    /// DIR` continues an interrupted schedule.
    Schedule {
        #[command(flatten)]
        search: SearchArgs,
        /// Speed breakpoints in km/h, increasing, e.g. 30,60,90,120.
        #[arg(long, value_name = "V1,V2,...")]
        speeds: String,
        /// Take the robust gain from this GA run (a run directory or weights file) instead of
        /// tuning it.
        #[arg(long, value_name = "DIR")]
        robust: Option<PathBuf>,
    },
    /// Continue (or extend with --generations) a checkpointed run (GA or Pareto).
    Resume {
        /// Run directory (or its checkpoint.bin).
        dir: PathBuf,
        /// Extend the run to this many generations in total (its budget grows with it).
        #[arg(long)]
        generations: Option<usize>,
        /// Continue a run another hmas build (or a machine whose maths differ) started: its
        /// cached evaluations then mix with this build's.
        #[arg(long)]
        allow_other_build: bool,
        #[command(flatten)]
        exec: Exec,
    },
    /// Time histories and PSDs of the compared controllers (SVG + PNG), and GA convergence.
    Plot {
        /// Configuration file (TOML); it holds only what differs from the defaults [default: the
        /// embedded defaults].
        #[arg(long)]
        config: Option<PathBuf>,
        /// Default: both scenarios.
        #[arg(long, value_enum)]
        scenario: Option<Scenario>,
        /// Add "LQR (weights)" from a weights file ({"q": [11], "r": [4]}, a best.json or a run
        /// directory; q in the order zs_acc e1 e2 e3 e4 fd1 fd2 fd3 fd4 roll_acc pitch_acc).
        #[arg(long, conflicts_with = "run")]
        weights: Option<PathBuf>,
        /// Add "LQR (GA)" and the convergence plots from a run directory.
        #[arg(long)]
        run: Option<PathBuf>,
        /// Default: DIR/plots with --run, else ./plots.
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Export the best design of a run: the plant (A, B_u, B_ω, C, D_u, D_ω), Q_c, R_c, N_c, K,
    /// X, the poles and the RMS table, so that lqr(A, B_u, Q_c, R_c, N_c) rebuilds K.
    Export {
        /// Run directory or checkpoint file.
        run: PathBuf,
        /// Of a Pareto run: the front's design N (numbered from 0 as in front.json), or `knee`.
        #[arg(long, value_name = "N|knee")]
        design: Option<hmas_coordinator::pareto::FrontPick>,
        /// Output format.
        #[arg(long, value_enum, default_value = "json")]
        format: Format,
        /// Output file [default: stdout; required for npy and npz].
        #[arg(long)]
        out: Option<PathBuf>,
        /// Write the controller a car runs instead: from the measurements of [sensing] to the
        /// four forces (A_k, B_k, C_k, D_k, labelled), with K, L and the filter's design data;
        /// json or m.
        #[arg(long)]
        controller: bool,
        /// With --controller: also the controller discretised for an ECU sampling at HZ
        /// (zero-order hold), checked in closed loop with the plant held at that rate (refused
        /// when unstable); `auto` picks the lowest rate of 100 Hz … 20 kHz (1-2-5) at and above
        /// which the sampled loop holds at least 0.9 of the continuous margin.
        #[arg(long, value_name = "HZ|auto")]
        sample_rate: Option<hmas_coordinator::export_controller::SampleRate>,
        /// With --sample-rate: write the controller even if its sampled loop is unstable.
        #[arg(long)]
        allow_unstable: bool,
        /// Write the vehicle instead (the design plant with the commands and road heights as
        /// inputs, the 11 indices and every catalogue sensor as outputs): --format c or fmu;
        /// --sample-rate sets the step it precomputes and proposes.
        #[arg(long)]
        plant: bool,
    },
    /// Run a design's sampled loop as the car would (SPEC §17 timing: the controller at its
    /// tick, the vehicle held over it, the road held, no sensor noise, from rest): DIR/road.csv
    /// (the road record, the same that an FMU or C test bench takes) and DIR/sampled.csv (the
    /// commands and every vehicle output per tick), with the RMS table.
    Simulate {
        /// Run directory or checkpoint file.
        run: PathBuf,
        /// Of a Pareto run: the front's design N, or `knee`.
        #[arg(long, value_name = "N|knee")]
        design: Option<hmas_coordinator::pareto::FrontPick>,
        /// The controller's rate: HZ, or auto as for `hmas export --controller`.
        #[arg(long, value_name = "HZ|auto")]
        sample_rate: hmas_coordinator::export_controller::SampleRate,
        /// Seconds of random road at the first condition's speed (ignored with --road).
        #[arg(long, default_value_t = 5.0)]
        seconds: f64,
        /// Seed of the random road.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// A road record to run on instead (a road.csv that hmas simulate wrote, at this rate).
        #[arg(long, value_name = "FILE")]
        road: Option<PathBuf>,
        /// Simulate a controller whose sampled loop is unstable (it diverges: the run says when).
        #[arg(long)]
        allow_unstable: bool,
        /// Output directory.
        #[arg(long)]
        out: PathBuf,
    },
    /// Solve a continuous algebraic Riccati equation from a JSON file {"a","b","q","r","n"?}.
    Care {
        /// JSON file with row-major matrices "a" (n×n), "b" (n×m), "q" (n×n), "r" (m×m) and
        /// optionally "n" (n×m).
        #[arg(long)]
        input: PathBuf,
        /// Print JSON (X, K, residual, poles, route) instead of text.
        #[arg(long)]
        json: bool,
    },
    /// Evaluate weight sets for another optimiser: one {"q": [11], "r": [4]} per input line
    /// (JSON Lines), one outcome per output line in the same order.
    Evaluate {
        /// Input file, or - for stdin.
        #[arg(long)]
        input: PathBuf,
        /// Configuration file (TOML) [default: the embedded defaults].
        #[arg(long)]
        config: Option<PathBuf>,
        /// Evaluation threads [default: the number of cores].
        #[arg(long)]
        threads: Option<usize>,
    },
    /// Serve evaluations: started by `hmas run` as a local worker, or on a worker host with
    /// --nats URL to join runs over NATS.
    Worker(WorkerArgs),
}

/// What `hmas run` and `hmas pareto` share: the config, where to evaluate, where to write, and
/// the search's seed and size (`[ga]` for the GA, `[pareto]` for the Pareto search).
#[derive(clap::Args)]
struct SearchArgs {
    /// Configuration file (TOML); it holds only what differs from the defaults [default: the
    /// embedded defaults].
    #[arg(long)]
    config: Option<PathBuf>,
    #[command(flatten)]
    exec: Exec,
    /// Run directory [default: runs/seed-<seed>-<unix time>, runs/pareto-<seed>-<unix time>].
    #[arg(long)]
    out: Option<PathBuf>,
    /// Seed [default: the seed of the config's search section (`[ga]` for run and schedule,
    /// `[pareto]` for pareto), 1].
    #[arg(long)]
    seed: Option<u64>,
    /// Designs per generation [default: the population of the config's search section (`[ga]`
    /// for run and schedule, `[pareto]` for pareto), 100].
    #[arg(long)]
    population: Option<usize>,
    /// Generations; the budget is population × generations evaluations [default: the
    /// generations of the config's search section (`[ga]` for run and schedule, `[pareto]` for
    /// pareto), 200].
    #[arg(long)]
    generations: Option<usize>,
}

impl SearchArgs {
    /// The run's configuration with the command line's overrides applied by `set` (seed,
    /// population, generations) to the search's own section, validated and checked for
    /// plausibility.
    fn config(
        &self,
        allow: bool,
        set: impl FnOnce(&mut RunConfig, Option<u64>, Option<usize>, Option<usize>),
    ) -> Result<RunConfig> {
        let mut cfg = RunConfig::load_or_default(self.config.as_deref())?;
        set(&mut cfg, self.seed, self.population, self.generations);
        cfg.validate()?;
        cfg.check_plausible(allow)?;
        Ok(cfg)
    }
}

/// The command line's seed, population and generations applied to `[ga]`.
fn ga_overrides(
    c: &mut RunConfig,
    seed: Option<u64>,
    population: Option<usize>,
    generations: Option<usize>,
) {
    c.ga.seed = seed.unwrap_or(c.ga.seed);
    c.ga.population = population.unwrap_or(c.ga.population);
    c.ga.generations = generations.unwrap_or(c.ga.generations);
}

#[derive(clap::Args)]
struct WorkerArgs {
    /// Configuration file (TOML); its model hash must match the coordinator's. Required for a
    /// local worker; a remote worker without one uses the coordinator's.
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// Join runs as a remote worker through this NATS server (nats://host:4222; a
    /// comma-separated list for a cluster).
    #[arg(long, value_name = "URL", env = "HMAS_NATS_URL")]
    nats: Option<String>,
    /// Subject prefix of the run (the coordinator's --nats-subject).
    #[arg(long, default_value = hmas_proto::nats::DEFAULT_SUBJECT, requires = "nats")]
    subject: String,
    /// Evaluation threads of a remote worker [default: the number of cores].
    #[arg(long, requires = "nats")]
    threads: Option<usize>,
    /// Exit after one run instead of waiting for the next.
    #[arg(long, requires = "nats")]
    once: bool,
    #[command(flatten)]
    auth: NatsArgs,
    /// iceoryx2 service prefix of the run [default: $HMAS_IPC_PREFIX].
    #[arg(long, hide = true)]
    prefix: Option<String>,
    /// Worker slot id [default: $HMAS_IPC_WORKER_ID].
    #[arg(long, hide = true)]
    worker_id: Option<u32>,
    /// Protocol version announced in the hello (tests of the refusal only).
    #[arg(long, hide = true)]
    protocol_version: Option<u32>,
    /// Stop answering (hang) after this many evaluations (tests of the hung-worker handling only).
    #[arg(long, hide = true)]
    hang_after: Option<u64>,
    /// Answer wrongly: forge or garbage (tests of the coordinator's checks only).
    #[arg(long, hide = true)]
    lie: Option<hmas_worker::Lie>,
}

/// How a process authenticates to the NATS server. Secrets come from the environment (never the
/// command line, where `ps` shows them) or from files.
#[derive(Clone, Default, clap::Args)]
struct NatsArgs {
    /// NATS user name (with HMAS_NATS_PASSWORD).
    #[arg(long = "nats-user", env = "HMAS_NATS_USER", value_name = "USER")]
    user: Option<String>,
    /// File holding an nkey seed (SU...).
    #[arg(long = "nats-nkey", env = "HMAS_NATS_NKEY", value_name = "FILE")]
    nkey_file: Option<PathBuf>,
    /// NATS credentials file (JWT + nkey seed, as written by `nsc`).
    #[arg(long = "nats-creds", env = "HMAS_NATS_CREDS", value_name = "FILE")]
    creds_file: Option<PathBuf>,
    /// CA certificate (PEM) to verify the server; implies TLS.
    #[arg(long = "nats-tls-ca", env = "HMAS_NATS_TLS_CA", value_name = "FILE")]
    tls_ca: Option<PathBuf>,
    /// Client certificate (PEM) for mutual TLS, with --nats-tls-key.
    #[arg(
        long = "nats-tls-cert",
        env = "HMAS_NATS_TLS_CERT",
        value_name = "FILE"
    )]
    tls_cert: Option<PathBuf>,
    /// Client private key (PEM) for mutual TLS, with --nats-tls-cert.
    #[arg(long = "nats-tls-key", env = "HMAS_NATS_TLS_KEY", value_name = "FILE")]
    tls_key: Option<PathBuf>,
    /// Require TLS even without a CA file (system roots).
    #[arg(long = "nats-tls", env = "HMAS_NATS_TLS")]
    require_tls: bool,
    /// Connect without credentials. Only for a NATS server that is itself closed to others.
    #[arg(long = "nats-no-auth")]
    no_auth: bool,
}

impl NatsArgs {
    /// The password and token come from the environment only (never the command line).
    fn auth(&self) -> NatsAuth {
        let secret = |name: &str| std::env::var(name).ok().filter(|v| !v.is_empty());
        NatsAuth {
            user: self.user.clone(),
            password: secret("HMAS_NATS_PASSWORD"),
            token: secret("HMAS_NATS_TOKEN"),
            nkey_file: self.nkey_file.clone(),
            creds_file: self.creds_file.clone(),
            tls_ca: self.tls_ca.clone(),
            tls_cert: self.tls_cert.clone(),
            tls_key: self.tls_key.clone(),
            require_tls: self.require_tls,
            no_auth: self.no_auth,
        }
    }
}

/// Where evaluations run: in-process, local worker processes, remote workers over NATS.
#[derive(Clone, clap::Args)]
struct Exec {
    /// Local worker processes (iceoryx2). 0 = in-process threads, or remote workers only with
    /// --nats. Default: the number of cores.
    #[arg(long)]
    workers: Option<usize>,
    /// Seconds before a worker that holds work without answering counts as hung.
    #[arg(long, default_value_t = 30.0)]
    eval_timeout: f64,
    /// Also let remote workers (`hmas worker --nats URL`) join through this NATS server.
    #[arg(long, value_name = "URL", env = "HMAS_NATS_URL")]
    nats: Option<String>,
    /// Subject prefix of this run on the NATS server (distinct for concurrent runs).
    #[arg(long, default_value = hmas_proto::nats::DEFAULT_SUBJECT, requires = "nats")]
    nats_subject: String,
    /// Seconds without a heartbeat after which a remote worker is lost.
    #[arg(long, default_value_t = 3.0, requires = "nats")]
    heartbeat_timeout: f64,
    /// Share (0–1) of the results of worker processes that the coordinator re-evaluates at
    /// random to catch wrong ones, besides every would-be best and each worker's first 20.
    #[arg(long, default_value_t = 0.03)]
    verify_share: f64,
    /// NATS users (comma-separated) whose every result the coordinator re-evaluates before the
    /// search sees it, so that the run's outcome does not depend on them (a wrong result bans
    /// the user for the run). Costs the coordinator one evaluation per result of theirs.
    #[arg(
        long,
        value_name = "USERS",
        value_delimiter = ',',
        requires = "nats",
        env = "HMAS_NATS_UNTRUSTED"
    )]
    untrusted_accounts: Vec<String>,
    #[command(flatten)]
    auth: NatsArgs,
}

/// `--untrusted-accounts`: NATS user names as they appear in a worker's subjects (its inbox
/// `_INBOX_<user>` and work branch), so that a name that could never match is an error, not a
/// setting that silently trusts everyone.
fn untrusted_accounts(names: &[String]) -> Result<std::collections::BTreeSet<String>> {
    let mut out = std::collections::BTreeSet::new();
    for n in names {
        let n = n.trim();
        if n.is_empty() {
            continue;
        }
        if hmas_transport::nats::auth::subject_token(n) != n {
            bail!(
                "--untrusted-accounts: {n:?} is not a NATS user name an hmas worker can have \
                 (letters, digits, - and _ only): give the user names of \
                 deploy/nats/nats-server.conf, e.g. --untrusted-accounts worker2,worker3"
            );
        }
        out.insert(n.to_owned());
    }
    Ok(out)
}

impl Exec {
    fn options(&self) -> Result<ExecOptions> {
        let secs = |s: f64, what: &str| {
            Duration::try_from_secs_f64(s)
                .ok()
                .filter(|d| !d.is_zero())
                .ok_or_else(|| anyhow!("--{what} must be a positive number of seconds, got {s}"))
        };
        let nats = match &self.nats {
            Some(url) => {
                hmas_transport::nats::refuse_url_credentials(url).map_err(|e| anyhow!("{e}"))?;
                Some(NatsOptions {
                    url: url.clone(),
                    subject: self.nats_subject.clone(),
                    heartbeat_timeout: secs(self.heartbeat_timeout, "heartbeat-timeout")?,
                    auth: self.auth.auth(),
                    untrusted_accounts: untrusted_accounts(&self.untrusted_accounts)?,
                })
            }
            None => None,
        };
        if !(0.0..=1.0).contains(&self.verify_share) {
            bail!(
                "--verify-share must be a share in [0, 1], got {}",
                self.verify_share
            );
        }
        Ok(ExecOptions {
            workers: self.workers,
            eval_timeout: secs(self.eval_timeout, "eval-timeout")?,
            nats,
            verify: VerifyPolicy {
                share: self.verify_share,
                ..VerifyPolicy::default()
            },
        })
    }
}

#[derive(Clone, Copy, clap::ValueEnum)]
enum Scenario {
    Random,
    Bump,
}

impl Scenario {
    fn kind(self) -> ScenarioKind {
        match self {
            Scenario::Random => ScenarioKind::Random,
            Scenario::Bump => ScenarioKind::Bump,
        }
    }
}

#[derive(Clone, Copy, clap::ValueEnum)]
enum Kind {
    Time,
    Stationary,
}

impl Kind {
    fn kind(self) -> EvaluatorKind {
        match self {
            Kind::Time => EvaluatorKind::Time,
            Kind::Stationary => EvaluatorKind::Stationary,
        }
    }
}

fn main() -> ExitCode {
    // Output into a closed pipe (`hmas compare | head`) ends the process quietly, as for any
    // Unix tool, instead of a panic on the failed write.
    #[cfg(unix)]
    // SAFETY: restoring the default action of one signal before any thread is started.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    // iceoryx2 warns once per process that no config file exists; IOX2_LOG_LEVEL overrides.
    iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Error);
    // Candidates are evaluated side by side; faer must not split small products across threads.
    faer::set_global_parallelism(faer::Par::Seq);
    // HMAS_NO_WIDE forces the portable kernels (the results are the same bit for bit).
    if std::env::var_os("HMAS_NO_WIDE").is_some() {
        hmas_model::linalg::dense::set_wide_kernels(false);
    }
    let cli = Cli::parse();
    let allow = cli.allow_implausible;
    match dispatch(
        cli.cmd.unwrap_or_else(|| {
            // No subcommand = `hmas run` with its defaults (and the environment's HMAS_NATS_*).
            Cli::parse_from(["hmas", "run"]).cmd.expect("run")
        }),
        allow,
    ) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("hmas: error: {e:#}");
            // 2: the search finished, but its best design is infeasible.
            let infeasible = e
                .downcast_ref::<hmas_coordinator::commands::run::InfeasibleBest>()
                .is_some();
            ExitCode::from(if infeasible { 2 } else { 1 })
        }
    }
}

/// Loads the configuration a command will use and refuses implausible values before any work.
fn plausible(config: Option<&std::path::Path>, allow: bool) -> Result<()> {
    RunConfig::load_or_default(config)?.check_plausible(allow)
}

fn dispatch(cmd: Cmd, allow: bool) -> Result<ExitCode> {
    match cmd {
        Cmd::Config { config: None } => print!("{}", default_text()),
        Cmd::Config { config: Some(f) } => print!("{}", RunConfig::load(&f)?.to_toml_string()),
        Cmd::Compare {
            config,
            scenario,
            evaluator,
            weights,
            json,
        } => {
            plausible(config.as_deref(), allow)?;
            commands::compare::run(
                config.as_deref(),
                scenario.map(Scenario::kind),
                evaluator.map(Kind::kind),
                weights.as_deref(),
                json,
            )?
        }
        Cmd::Gain {
            weights,
            config,
            format,
            out,
        } => {
            plausible(config.as_deref(), allow)?;
            commands::gain::run(&weights, config.as_deref(), format, out)?
        }
        Cmd::Care { input, json } => commands::care::run(&input, json)?,
        Cmd::Evaluate {
            input,
            config,
            threads,
        } => {
            plausible(config.as_deref(), allow)?;
            // 0: rayon's default, the number of cores.
            commands::evaluate::run(&input, config.as_deref(), threads.unwrap_or(0))?
        }
        Cmd::Run(args) => {
            let cfg = args.config(allow, ga_overrides)?;
            let dir = args
                .out
                .clone()
                .unwrap_or_else(|| commands::run::default_dir(cfg.ga.seed));
            commands::run::start(cfg, &dir, &args.exec.options()?)?
        }
        Cmd::Schedule {
            search,
            speeds,
            robust,
        } => {
            let speeds = hmas_coordinator::schedule::parse_speeds(&speeds)?;
            let cfg = search.config(allow, ga_overrides)?;
            let dir = search
                .out
                .clone()
                .unwrap_or_else(hmas_coordinator::schedule::default_dir);
            hmas_coordinator::schedule::run(
                cfg,
                &speeds,
                &dir,
                robust.as_deref(),
                &search.exec.options()?,
            )?
        }
        Cmd::Pareto { search, ga } => {
            let cfg = search.config(allow, |c, seed, population, generations| {
                c.pareto.seed = seed.unwrap_or(c.pareto.seed);
                c.pareto.population = population.unwrap_or(c.pareto.population);
                c.pareto.generations = generations.unwrap_or(c.pareto.generations);
            })?;
            let dir = search
                .out
                .clone()
                .unwrap_or_else(|| commands::run::default_dir_named("pareto", cfg.pareto.seed));
            hmas_coordinator::pareto::start(cfg, &dir, &search.exec.options()?, ga.as_deref())?
        }
        Cmd::Resume {
            dir,
            generations,
            allow_other_build,
            exec,
        } => commands::run::resume(&dir, generations, allow_other_build, &exec.options()?)?,
        Cmd::Plot {
            config,
            scenario,
            weights,
            run,
            out,
        } => commands::plot::run(
            config.as_deref(),
            scenario.map(Scenario::kind),
            weights.as_deref(),
            run.as_deref(),
            out,
        )?,
        Cmd::Export {
            run,
            design,
            format,
            out,
            controller,
            sample_rate,
            allow_unstable,
            plant,
        } => commands::export::run(
            &run,
            design,
            format,
            out,
            commands::export::What {
                controller,
                plant,
                sample_rate,
                allow_unstable,
            },
        )?,
        Cmd::Simulate {
            run,
            design,
            sample_rate,
            seconds,
            seed,
            road,
            allow_unstable,
            out,
        } => commands::simulate::run(
            &run,
            design,
            sample_rate,
            commands::simulate::Road {
                seconds,
                seed,
                file: road,
            },
            allow_unstable,
            &out,
        )?,
        Cmd::Worker(w) => return Ok(worker(w)),
    }
    Ok(ExitCode::SUCCESS)
}

/// `hmas worker`: local (started by `hmas run`) or remote (`--nats URL`).
fn worker(w: WorkerArgs) -> ExitCode {
    if let Some(url) = w.nats.clone() {
        if let Err(e) = hmas_transport::nats::refuse_url_credentials(&url) {
            eprintln!("hmas worker: {e}");
            return ExitCode::from(2);
        }
        let config = match w
            .config
            .as_deref()
            .map(hmas_worker::load_config)
            .transpose()
        {
            Ok(c) => c,
            Err(e) => {
                eprintln!("hmas worker: {e}");
                return ExitCode::from(2);
            }
        };
        let opts = hmas_worker::remote::RemoteOptions {
            url,
            subject: w.subject,
            threads: w
                .threads
                .unwrap_or_else(hmas_coordinator::backend::default_workers),
            once: w.once,
            config,
            protocol_version: w.protocol_version.unwrap_or(hmas_proto::PROTOCOL_VERSION),
            hang_after: w.hang_after,
            lie: w.lie,
            auth: w.auth.auth(),
        };
        return match hmas_worker::remote::run(opts) {
            Ok(()) => ExitCode::SUCCESS,
            Err(e) => {
                eprintln!("hmas worker: {e}");
                ExitCode::from(e.exit_code())
            }
        };
    }
    let Some(config) = w.config else {
        eprintln!("hmas worker: --config FILE is required for a local worker (or pass --nats URL)");
        return ExitCode::from(2);
    };
    hmas_worker::local::serve(hmas_worker::local::LocalOptions {
        config,
        prefix: w.prefix,
        worker_id: w.worker_id,
        protocol_version: w.protocol_version,
        hang_after: w.hang_after,
        lie: w.lie,
    })
}
