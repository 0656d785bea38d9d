//! `hil mcu-serve`: the flight firmware in QEMU on a serial device.

use super::{Command, Exit};
use flight::ControllerChoice;
use plant::end::StopFlag;
use std::path::PathBuf;

/// `hil mcu-serve`'s flags.
#[derive(clap::Args)]
pub(crate) struct McuServeArgs {
    /// Control law of the firmware.
    #[arg(long, value_enum, default_value = "mpc")]
    controller: ControllerChoice,
    /// The plant runs in real time: the start-up options of `hil run --flight mcu
    /// --realtime` (the compute time in FlightStatus).
    #[arg(long)]
    realtime: bool,
    /// QEMU's -serial device for UART0: pty, tcp:HOST:PORT,server=on,wait=off,
    /// unix:PATH,server=on,wait=off, /dev/ttyUSB0, ...
    #[arg(long, default_value = "pty")]
    serial: String,
    /// Also write the pty's path into this file (once QEMU has made it); it must not exist.
    #[arg(long)]
    pty_file: Option<PathBuf>,
    /// Do not build the firmware first (use the image built before, or $HIL_MCU_ELF).
    #[arg(long)]
    no_build: bool,
    /// Print only errors.
    #[arg(short, long)]
    quiet: bool,
}

impl Command for McuServeArgs {
    fn validate(&self) -> Result<(), String> {
        match &self.pty_file {
            Some(p) if p.symlink_metadata().is_ok() => Err(format!(
                "--pty-file {} exists: it is written only when new (remove it, or choose another path)",
                p.display()
            )),
            _ => Ok(()),
        }
    }

    fn plan(&self) -> Result<outputs::Plan, String> {
        let mut p = outputs::Plan::new("hil mcu-serve");
        if let Some(f) = &self.pty_file {
            p.file(f);
        }
        Ok(p)
    }

    fn execute(self) -> Result<Exit, String> {
        let stop =
            StopFlag::on_signals().map_err(|e| format!("cannot handle SIGINT/SIGTERM: {e}"))?;
        let o = crate::mcu::ServeOptions {
            controller: self.controller,
            realtime: self.realtime,
            serial: self.serial,
            pty_file: self.pty_file,
            build_firmware: !self.no_build,
            quiet: self.quiet,
        };
        crate::mcu::serve(&o, &stop).map(|()| 0)
    }
}
