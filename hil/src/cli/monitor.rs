//! `hil monitor`: a live dashboard of a SocketCAN interface (it only listens).

use super::common::{check_terminal, CspAddrArgs};
use super::{Command, Exit};

/// `hil monitor`'s flags.
#[derive(clap::Args)]
pub(crate) struct MonitorArgs {
    /// The CAN interface (vcan0, can0).
    #[arg(long, default_value = "vcan0")]
    bus: bus::BusChoice,
    /// The run's transport: native, or csp1 / csp2 (CFP frames are decoded back to the
    /// native frames they carry).
    #[arg(long, default_value = "native")]
    transport: bus::csp::Transport,
    #[command(flatten)]
    csp: CspAddrArgs,
}

impl MonitorArgs {
    fn interface(&self) -> Result<&str, String> {
        self.bus.interface().ok_or_else(|| {
            "hil monitor listens on a SocketCAN interface; to watch the in-process bus, run `hil run --monitor`".to_string()
        })
    }
}

impl Command for MonitorArgs {
    fn validate(&self) -> Result<(), String> {
        self.interface()?;
        check_terminal()
    }

    fn plan(&self) -> Result<outputs::Plan, String> {
        Ok(outputs::Plan::new("hil monitor"))
    }

    fn execute(self) -> Result<Exit, String> {
        let iface = self.interface()?;
        let csp = crate::monitor::sniffer(self.transport, self.csp.addrs())?;
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .map_err(|e| e.to_string())?;
        let s = rt.block_on(async {
            let mut b = bus::AnyBus::open_socketcan(iface, &[]).map_err(|e| e.to_string())?;
            crate::monitor::watch(&mut b, iface, None, std::time::Duration::from_secs(1), csp).await
        })?;
        let c = s.checker.counts();
        println!(
            "hil monitor: {iface}: {} frames ({} accepted), {} commands missing, {} late",
            s.ids.values().map(|c| c.total).sum::<u64>(),
            c.ok,
            s.commands_missing,
            s.commands_late
        );
        Ok(0)
    }
}
