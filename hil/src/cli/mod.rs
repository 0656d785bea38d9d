//! The `hil` command line, in cargo's shape: one module per subcommand, each with its flags
//! (`Args`), their checks in one place ([`Command::validate`]), the files it reads and writes
//! ([`Command::plan`], checked by the output-safety rule before anything is written) and its
//! call into the library ([`Command::execute`]). This module only parses and dispatches.
//!
//! To add a subcommand: a file here with an `Args` struct implementing [`Command`], and one
//! arm in [`Cmd`] and in [`run_cmd`].

mod campaign;
mod common;
mod compare;
mod convert;
mod csp_decode;
mod ensemble;
mod ensemble_plot;
mod mcap;
mod mcu_serve;
mod merge;
mod monitor;
mod replay;
mod run;

use clap::{Parser, Subcommand};
use std::process::ExitCode;

pub use common::CspAddrArgs;

/// Hardware-in-the-loop detumbling bench for the Q-Li CubeSat (one x-axis magnetorquer).
///
/// `hil run` runs the plant and the flight software together: by default both in this
/// process on the in-process virtual bus (real encoded frames, any machine); with `--bus vcan0`
/// as two processes on SocketCAN; with `--flight external` only the plant, waiting for an
/// outside node (a real OBC) to answer.
///
/// No command writes onto what it reads, or one of its outputs onto another; an existing file
/// is replaced only with `--force`. `--out` of `hil run` must be new or empty; `--force`
/// reuses a folder an earlier run wrote by deleting exactly the files that run recorded in its
/// marker (DIR/.hil-run), and refuses a folder holding anything else. A lock file
/// (DIR/.hil.lock) stops two runs writing one folder at once. summary.json's `status` and the
/// exit status say how the run ended (docs/OUTPUTS.md, "Status and exit codes").
#[derive(Parser)]
#[command(version, about, long_about)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// One closed-loop run; writes truth.csv, bus.log, flight_status.csv, summary.json, figures.
    Run(run::RunArgs),
    /// Writes a run folder (truth.csv, bus.log, flight_status.csv) as one MCAP file for
    /// Foxglove or PlotJuggler: raw CAN frames, every frame decoded into its signals, the
    /// truth state and the flight status, as JSON channels with JSON schemas.
    Mcap(mcap::McapArgs),
    /// A live dashboard of the frames on a SocketCAN interface (a run of `hil run --bus`,
    /// `plant` or a real OBC): it only listens. Ends at the plant's last step, or on q.
    Monitor(monitor::MonitorArgs),
    /// The flight firmware in QEMU (mps2-an386) with its UART0 on a serial device, no bridge:
    /// e.g. `--serial pty` for `slcand` to make a SocketCAN interface of (docs/OBC_GUIDE.md
    /// section 10). Prints the pty's path; runs until SIGINT/SIGTERM.
    McuServe(mcu_serve::McuServeArgs),
    /// A seeded ensemble: N runs with perturbed initial rates (and the dispersions of the
    /// scenario's [ensemble] table), in parallel; one JSON line each, with the member's inputs.
    /// A progress bar on stderr (when a terminal); the statistics on stdout with --out (on
    /// stderr without, where stdout carries the lines). Exit status 1 if a member failed (its
    /// line says why); Ctrl-C/SIGTERM ends it after the members running, with their lines and
    /// the statistics of those done (exit status 130/143).
    Ensemble(ensemble::EnsembleArgs),
    /// Draws the comparison figure of two run folders (a B-dot and an MPC run, in any order):
    /// each panel is labelled with the controller its run's summary.json names, B-dot on top.
    Compare(compare::CompareArgs),
    /// Replays a recorded log's sensor frames (candump, Vector ASC or BLF, PEAK TRC,
    /// python-can CSV) into flight software and compares its
    /// answers with the recorded commands (exit status 1 on a mismatch).
    Replay(replay::ReplayCmd),
    /// Decodes a log (any format of `hil convert`) of a CSP run (its 29-bit CFP frames, e.g. `candump -L vcan0`)
    /// into the native frames its packets carry between plant and flight, written as a candump
    /// log to stdout (each stamped with the time of its packet's last frame); counts on stderr.
    CspDecode(csp_decode::CspDecodeArgs),
    /// Converts a CAN log between formats (candump, Vector ASC and BLF, PEAK TRC, python-can
    /// CSV: from the extensions or --format/--out-format); frames the output cannot hold are
    /// counted by kind and named.
    Convert(convert::ConvertArgs),
    /// Runs a campaign file's cases (each a run, ensemble or replay) and judges their outputs
    /// against its expectations: JUnit XML (--junit), a Markdown summary, exit status 1 if an
    /// expectation failed, 2 if a case could not run (docs/CAMPAIGNS.md).
    Campaign(campaign::CampaignArgs),
    /// Merges ensemble JSON-lines files (shards) and prints the statistics as JSON. Refuses
    /// shards of different ensembles and members recorded twice; failed or missing members
    /// are named on stderr and make the exit status 1 (unless --allow-incomplete).
    Merge(merge::MergeArgs),
    /// Draws the detumble-time distribution (CDF, one curve per ensemble, e.g. per controller)
    /// of ensemble results files: DIR/detumble_cdf.png and .svg.
    EnsemblePlot(ensemble_plot::EnsemblePlotArgs),
}

/// The exit status of a command that did not fail (an error is exit status 1).
pub(crate) type Exit = u8;

/// One subcommand: checks, files, work. [`dispatch`] calls them in that order, so nothing is
/// read for work, and nothing written, before the flags and the paths are known to be sane.
pub(crate) trait Command {
    /// Every flag conflict and out-of-range value of the command, in one place.
    fn validate(&self) -> Result<(), String> {
        Ok(())
    }
    /// What the command reads and writes (the output-safety rule checks it).
    fn plan(&self) -> Result<outputs::Plan, String>;
    /// Does the work.
    fn execute(self) -> Result<Exit, String>;
}

fn dispatch(c: impl Command) -> Result<Exit, String> {
    c.validate()?;
    c.plan()?.check()?;
    c.execute()
}

fn run_cmd(cmd: Cmd) -> Result<Exit, String> {
    match cmd {
        Cmd::Run(a) => dispatch(a),
        Cmd::Mcap(a) => dispatch(a),
        Cmd::Monitor(a) => dispatch(a),
        Cmd::McuServe(a) => dispatch(a),
        Cmd::Ensemble(a) => dispatch(a),
        Cmd::Compare(a) => dispatch(a),
        Cmd::Replay(a) => dispatch(a),
        Cmd::CspDecode(a) => dispatch(a),
        Cmd::Convert(a) => dispatch(a),
        Cmd::Merge(a) => dispatch(a),
        Cmd::Campaign(a) => dispatch(a),
        Cmd::EnsemblePlot(a) => dispatch(a),
    }
}

/// Parses the command line and runs it; the `hil` binary is this function.
pub fn main() -> ExitCode {
    let cli = Cli::parse();
    match run_cmd(cli.cmd) {
        Ok(code) => ExitCode::from(code),
        Err(e) => {
            eprintln!("hil: error: {e}");
            ExitCode::FAILURE
        }
    }
}
