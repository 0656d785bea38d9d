//! Which bus a command runs on, as the command lines give it (`--bus virtual`, `--bus vcan0`).

use std::fmt;
use std::str::FromStr;

/// Longest interface name Linux takes (IFNAMSIZ is 16 with the terminating NUL).
const IFNAME_MAX: usize = 15;

/// A bus named on a command line: the in-process virtual bus, or a SocketCAN interface.
///
/// Parsed once (`"virtual"` or an interface name the kernel could have), so that commands
/// match on the variant instead of comparing strings.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub enum BusChoice {
    /// The in-process bus: both nodes in one process ([`crate::virtual_bus`]).
    Virtual,
    /// A SocketCAN interface by name (`vcan0`, `can0`, `slcan0`).
    SocketCan(String),
}

impl BusChoice {
    /// The SocketCAN interface, if this is one.
    pub fn interface(&self) -> Option<&str> {
        match self {
            BusChoice::Virtual => None,
            BusChoice::SocketCan(name) => Some(name),
        }
    }

    /// Whether this is the in-process bus.
    pub fn is_virtual(&self) -> bool {
        matches!(self, BusChoice::Virtual)
    }
}

impl FromStr for BusChoice {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        if s == "virtual" {
            return Ok(BusChoice::Virtual);
        }
        let bad = |why: &str| {
            Err(format!(
                "bus '{s}' {why}: give `virtual` (the in-process bus) or a CAN interface name such as vcan0 or can0"
            ))
        };
        if s.is_empty() {
            return bad("is empty");
        }
        if s.len() > IFNAME_MAX {
            return bad(&format!(
                "is longer than {IFNAME_MAX} bytes (Linux's limit)"
            ));
        }
        if s == "."
            || s == ".."
            || s.chars()
                .any(|c| c == '/' || c == ':' || c.is_whitespace() || c.is_control())
        {
            return bad("cannot be an interface name");
        }
        Ok(BusChoice::SocketCan(s.to_string()))
    }
}

impl fmt::Display for BusChoice {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            BusChoice::Virtual => f.write_str("virtual"),
            BusChoice::SocketCan(name) => f.write_str(name),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::BusChoice;

    #[test]
    fn names_parse_into_their_variant_and_print_back() {
        assert_eq!("virtual".parse(), Ok(BusChoice::Virtual));
        assert_eq!("vcan0".parse(), Ok(BusChoice::SocketCan("vcan0".into())));
        for s in ["virtual", "vcan0", "can0", "slcan0"] {
            assert_eq!(s.parse::<BusChoice>().unwrap().to_string(), s);
        }
        for bad in ["", "a/b", "has space", "sixteen-bytes-xx", "..", "can:0"] {
            let e = bad.parse::<BusChoice>().unwrap_err();
            assert!(e.contains("virtual") && e.contains("vcan0"), "{bad}: {e}");
        }
        assert_eq!(BusChoice::Virtual.interface(), None);
        assert_eq!(
            BusChoice::SocketCan("can0".into()).interface(),
            Some("can0")
        );
    }
}
