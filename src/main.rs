//! The `skinwire` command line: `serve`, `inspect`, `export`, `deform`,
//! `subdivide`, `analyze`, `probe`, and with the `tools` feature (on by
//! default) `report`, `bench`, `loadtest` and `soak`. It parses arguments
//! and calls the library (`cli/` holds each command's flags); errors go to
//! stderr as one line, with a non-zero exit code.

mod cli;

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};
use skinwire::deployment::{self, LogFormat, ServeOptions};

#[derive(Parser)]
#[command(
    name = "skinwire",
    version,
    about = "Real-time skinned-mesh deformation"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run the HTTP and WebSocket service on a data folder.
    Serve(Box<ServeOptions>),
    /// Print a rig's summary (vertices, triangles, joints, clips, warnings) as JSON.
    Inspect {
        /// A GLB or self-contained glTF file.
        file: PathBuf,
    },
    /// Write a rig as skinwire stores it: a skinned GLB with joints, weights,
    /// inverse bind matrices, clips, materials and textures.
    Export {
        /// A GLB or self-contained glTF file.
        file: PathBuf,
        /// Output GLB.
        #[arg(long)]
        out: PathBuf,
    },
    /// Deform a rig offline, through the same core as the service.
    Deform(cli::rig::DeformArgs),
    /// Cast rays against a posed rig's surface, offline, as `POST …/raycast` does; JSON out.
    Raycast(cli::hits::RaycastArgs),
    /// Subdivide the triangles near joints (paper §3, 1:3 or 1:4) into a new skinned GLB.
    Subdivide(cli::paper::SubdivideArgs),
    /// Measure skin quality (curvature, distance, volume) per method and joint, as JSON.
    Analyze(cli::paper::AnalyzeArgs),
    #[cfg(feature = "tools")]
    /// Reproduce the paper's experiments (Figs. 8, 9, 11, Tables 1–2) into a folder.
    Report(cli::paper::ReportArgs),
    /// Exit 0 if a URL answers 2xx (the container health check).
    Probe {
        /// What to fetch.
        #[arg(long, default_value = "http://127.0.0.1:8080/healthz")]
        url: String,
    },
    /// Drive a running server over loopback and report throughput and latency.
    #[cfg(feature = "tools")]
    Loadtest(Box<cli::measure::LoadtestArgs>),
    /// Posters and viewers on one rig for a long time, some viewers never
    /// reading: delivered frames, errors, latency, the others' rate with
    /// and without the stuck viewers, the server's peak RSS. Exits 1 when a
    /// figure misses its bound.
    #[cfg(feature = "tools")]
    Soak(cli::measure::SoakArgs),
    /// Time every skinning method on synthetic meshes (one run, ratios within it).
    #[cfg(feature = "tools")]
    Bench(cli::measure::BenchArgs),
}

fn main() -> ExitCode {
    let result = match Cli::parse().command {
        Command::Serve(options) => serve(&options),
        Command::Inspect { file } => cli::rig::inspect(&file),
        Command::Export { file, out } => cli::rig::export(&file, &out),
        Command::Deform(args) => cli::rig::deform(args),
        Command::Raycast(args) => cli::hits::raycast(args),
        Command::Subdivide(args) => cli::paper::subdivide(args),
        Command::Analyze(args) => cli::paper::analyze(args),
        Command::Probe { url } => cli::probe::probe(&url),
        #[cfg(feature = "tools")]
        Command::Report(args) => cli::paper::report(args),
        #[cfg(feature = "tools")]
        Command::Loadtest(args) => cli::measure::loadtest(*args),
        #[cfg(feature = "tools")]
        Command::Soak(args) => cli::measure::soak(args),
        #[cfg(feature = "tools")]
        Command::Bench(args) => cli::measure::bench(args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("skinwire: {e}");
            ExitCode::FAILURE
        }
    }
}

/// `skinwire serve`: logs to stdout in the format asked for, then runs
/// the service the library composes.
fn serve(options: &ServeOptions) -> Result<(), String> {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| {
        tracing_subscriber::EnvFilter::new("info,tower_http=warn,async_nats=warn")
    });
    // Colours only on a terminal: a log file or collector gets plain
    // text, and a server under load stops spending about 2% of its CPU
    // colouring the request span's fields (a profile at 8 REST clients).
    let builder = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stdout()));
    match options.log_format {
        LogFormat::Text => builder.init(),
        LogFormat::Json => builder.json().init(),
    }
    deployment::run(options).map_err(|e| e.to_string())
}
