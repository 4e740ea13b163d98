//! Sink addresses: `udp://HOST:PORT` and `serial:///dev/ttyX?baud=921600`.

use core::fmt;
use std::str::FromStr;

/// Baud rate of a `serial://` address without `?baud=`.
pub const DEFAULT_BAUD: u32 = 115_200;

/// Where a sink sends.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum SinkAddr {
    /// UDP to `host:port` (a name, an IPv4 address or a bracketed IPv6 address); one message per
    /// datagram.
    Udp {
        /// Host name or address (IPv6 without brackets).
        host: String,
        /// Destination port.
        port: u16,
    },
    /// A serial device.
    Serial {
        /// Absolute device path, e.g. `/dev/ttyTHS1`.
        path: String,
        /// Baud rate, bits/s.
        baud: u32,
    },
}

/// Why an address string is refused.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("bad sink address {address:?}: {reason} (expected udp://HOST:PORT or serial:///dev/ttyX?baud=N)")]
pub struct AddrError {
    /// The address as given.
    pub address: String,
    /// What is wrong with it.
    pub reason: String,
}

impl SinkAddr {
    /// Parses `udp://HOST:PORT` or `serial:///PATH[?baud=N]`.
    pub fn parse(address: &str) -> Result<Self, AddrError> {
        let err = |reason: &str| AddrError {
            address: address.to_owned(),
            reason: reason.to_owned(),
        };
        if let Some(rest) = address.strip_prefix("udp://") {
            let (host, port) = if let Some(v6) = rest.strip_prefix('[') {
                let (h, tail) = v6
                    .split_once(']')
                    .ok_or_else(|| err("IPv6 host without a closing ']'"))?;
                let port = tail
                    .strip_prefix(':')
                    .ok_or_else(|| err("missing :PORT after the host"))?;
                (h, port)
            } else {
                rest.rsplit_once(':')
                    .ok_or_else(|| err("missing :PORT after the host"))?
            };
            if host.is_empty() {
                return Err(err("empty host"));
            }
            if host.contains(['/', '?', '#', ' ']) || (!rest.starts_with('[') && host.contains(':'))
            {
                return Err(err("the host holds a character that is not allowed"));
            }
            let port: u16 = port
                .parse()
                .map_err(|_| err("the port is not a number in 1..=65535"))?;
            if port == 0 {
                return Err(err("the port is not a number in 1..=65535"));
            }
            return Ok(Self::Udp {
                host: host.to_owned(),
                port,
            });
        }
        if let Some(rest) = address.strip_prefix("serial://") {
            let (path, query) = match rest.split_once('?') {
                Some((p, q)) => (p, Some(q)),
                None => (rest, None),
            };
            if !path.starts_with('/') || path.len() < 2 {
                return Err(err("the device path must be absolute (serial:///dev/ttyX)"));
            }
            let mut baud = DEFAULT_BAUD;
            for pair in query.into_iter().flat_map(|q| q.split('&')) {
                match pair.split_once('=') {
                    Some(("baud", v)) => {
                        baud = v
                            .parse()
                            .ok()
                            .filter(|b| *b > 0)
                            .ok_or_else(|| err("baud is not a positive integer"))?;
                    }
                    _ => {
                        return Err(err(&format!(
                            "unknown query parameter {pair:?} (only baud=N)"
                        )))
                    }
                }
            }
            return Ok(Self::Serial {
                path: path.to_owned(),
                baud,
            });
        }
        Err(err("unknown scheme"))
    }

    /// True for UDP addresses.
    pub fn is_udp(&self) -> bool {
        matches!(self, Self::Udp { .. })
    }
}

impl FromStr for SinkAddr {
    type Err = AddrError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Self::parse(s)
    }
}

impl fmt::Display for SinkAddr {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Udp { host, port } if host.contains(':') => write!(f, "udp://[{host}]:{port}"),
            Self::Udp { host, port } => write!(f, "udp://{host}:{port}"),
            Self::Serial { path, baud } => write!(f, "serial://{path}?baud={baud}"),
        }
    }
}

#[cfg(test)]
mod test {
    use super::*;

    #[test]
    fn parses_the_documented_forms() {
        assert_eq!(
            SinkAddr::parse("udp://127.0.0.1:14550"),
            Ok(SinkAddr::Udp {
                host: "127.0.0.1".into(),
                port: 14550
            })
        );
        assert_eq!(
            SinkAddr::parse("udp://localhost:9"),
            Ok(SinkAddr::Udp {
                host: "localhost".into(),
                port: 9
            })
        );
        assert_eq!(
            SinkAddr::parse("udp://[::1]:5000"),
            Ok(SinkAddr::Udp {
                host: "::1".into(),
                port: 5000
            })
        );
        assert_eq!(
            SinkAddr::parse("serial:///dev/ttyTHS1?baud=921600"),
            Ok(SinkAddr::Serial {
                path: "/dev/ttyTHS1".into(),
                baud: 921_600
            })
        );
        assert_eq!(
            SinkAddr::parse("serial:///dev/ttyUSB0"),
            Ok(SinkAddr::Serial {
                path: "/dev/ttyUSB0".into(),
                baud: DEFAULT_BAUD
            })
        );
    }

    proptest::proptest! {
        #[test]
        fn parse_never_panics(s in "\\PC{0,40}", tail in "[a-z0-9:/?=&\\[\\]]{0,24}") {
            let _ = SinkAddr::parse(&s);
            for scheme in ["udp://", "serial://"] {
                if let Ok(a) = SinkAddr::parse(&format!("{scheme}{tail}")) {
                    // What parses prints back to an address that parses to the same thing.
                    proptest::prop_assert_eq!(SinkAddr::parse(&a.to_string()), Ok(a));
                }
            }
        }
    }

    #[test]
    fn display_round_trips() {
        for s in [
            "udp://127.0.0.1:14550",
            "udp://[::1]:5000",
            "serial:///dev/ttyS0?baud=57600",
        ] {
            assert_eq!(SinkAddr::parse(s).unwrap().to_string(), s);
        }
    }

    #[test]
    fn rejects_with_a_reason() {
        for (s, why) in [
            ("tcp://1.2.3.4:5", "unknown scheme"),
            ("udp://1.2.3.4", "missing :PORT"),
            ("udp://:80", "empty host"),
            ("udp://h:0", "1..=65535"),
            ("udp://h:70000", "1..=65535"),
            ("udp://::1:80", "not allowed"),
            ("udp://[::1:80", "closing"),
            ("serial://dev/ttyS0", "absolute"),
            ("serial:///dev/ttyS0?baud=fast", "baud"),
            ("serial:///dev/ttyS0?baud=0", "baud"),
            ("serial:///dev/ttyS0?parity=even", "unknown query"),
        ] {
            let e = SinkAddr::parse(s).unwrap_err();
            assert!(e.reason.contains(why), "{s}: {e}");
            assert!(e.to_string().contains(s));
        }
    }
}
