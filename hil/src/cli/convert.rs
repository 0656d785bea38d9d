//! `hil convert`: a CAN log from one format into another (candump, Vector ASC and BLF, PEAK
//! TRC, python-can CSV), written whole under a temporary name and renamed into place.

use super::{Command, Exit};
use bus::formats::{self, Format};
use std::path::PathBuf;

/// `hil convert`'s flags.
#[derive(clap::Args)]
pub(crate) struct ConvertArgs {
    /// The log to read.
    input: PathBuf,
    /// The log to write (never the input; an existing file only with --force).
    output: PathBuf,
    /// The input's format (candump, asc, blf, trc, csv; default: from its extension, .log
    /// and any other: candump).
    #[arg(long, value_parser = Format::from_name)]
    format: Option<Format>,
    /// The output's format (default: from its extension, which must then be one of .log,
    /// .asc, .blf, .trc, .csv).
    #[arg(long, value_parser = Format::from_name)]
    out_format: Option<Format>,
    /// Only this channel of the input (the interface or channel number).
    #[arg(long)]
    channel: Option<String>,
    /// Overwrite an existing output.
    #[arg(long)]
    force: bool,
}

impl ConvertArgs {
    fn out_format(&self) -> Result<Format, String> {
        Format::choose(self.out_format, &self.output)
    }
}

impl Command for ConvertArgs {
    fn validate(&self) -> Result<(), String> {
        self.out_format()?;
        outputs::check_new_file(&self.output, self.force)
    }

    fn plan(&self) -> Result<outputs::Plan, String> {
        let mut p = outputs::Plan::new("hil convert");
        p.input(&self.input);
        p.file(&self.output);
        Ok(p)
    }

    fn execute(self) -> Result<Exit, String> {
        let in_format = crate::replay::log_format(self.format, &self.input);
        let out_format = self.out_format()?;
        let counts = convert_file(
            (&self.input, in_format),
            (&self.output, out_format),
            self.channel.as_deref(),
            self.force,
        )?;
        println!(
            "{} ({in_format}) -> {} ({out_format}): {counts}",
            self.input.display(),
            self.output.display()
        );
        Ok(0)
    }
}

/// Converts the log `input` into `output` (written whole under a temporary name and renamed
/// into place: on an error `output` is untouched), only `channel` if given; returns what was
/// written and what was not, for people.
pub(crate) fn convert_file(
    (input, in_format): (&std::path::Path, Format),
    (output, out_format): (&std::path::Path, Format),
    channel: Option<&str>,
    force: bool,
) -> Result<String, String> {
    let file =
        std::fs::File::open(input).map_err(|e| format!("cannot open {}: {e}", input.display()))?;
    let reader = formats::Reader::new(in_format, std::io::BufReader::with_capacity(1 << 16, file));
    let out = outputs::AtomicFile::create(output, force)?;
    let mut writer = formats::Writer::new(out_format, out);
    let counts = formats::convert(reader, &mut writer, channel)
        .map_err(|e| format!("{}: {e}", input.display()))?;
    // Dropped on an error above, the temporary file is removed and `output` untouched.
    let out = writer
        .finish()
        .map_err(|e| format!("cannot write {}: {e}", output.display()))?;
    out.commit()?;
    Ok(counts.to_string())
}
