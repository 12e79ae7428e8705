//! MAVLink addresses as MAVLink tools (MAVProxy, mavlink-router, QGroundControl, the `mavlink`
//! crate) write them.

use crate::GatewayError;

#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Address {
    /// Listen on host:port; reply to whoever sent the last datagram.
    UdpIn(String),
    /// Send to host:port from an ephemeral port.
    UdpOut(String),
    /// Connect to a TCP server (`tcpout:` or `tcp:`).
    TcpOut(String),
    /// Listen for one TCP client.
    TcpIn(String),
    /// A serial device and its baud rate.
    Serial { path: String, baud: u32 },
}

impl Address {
    pub fn parse(s: &str) -> Result<Address, GatewayError> {
        let bad = |why: &str| GatewayError::Address(format!("`{s}`: {why}"));
        let (proto, rest) = s.split_once(':').ok_or_else(|| bad("expected PROTOCOL:..."))?;
        let host_port = |rest: &str| -> Result<String, GatewayError> {
            let (host, port) = rest.rsplit_once(':').ok_or_else(|| bad("expected HOST:PORT"))?;
            if host.is_empty() {
                return Err(bad("empty host"));
            }
            port.parse::<u16>().map_err(|_| bad("port is not a number 0..65535"))?;
            Ok(rest.to_string())
        };
        Ok(match proto {
            "udpin" => Address::UdpIn(host_port(rest)?),
            "udpout" | "udp" => Address::UdpOut(host_port(rest)?),
            "tcpout" | "tcp" => Address::TcpOut(host_port(rest)?),
            "tcpin" => Address::TcpIn(host_port(rest)?),
            "serial" => {
                let (path, baud) = rest.rsplit_once(':').ok_or_else(|| bad("expected serial:DEVICE:BAUD"))?;
                let baud = baud.parse::<u32>().map_err(|_| bad("baud is not a number"))?;
                if path.is_empty() {
                    return Err(bad("empty device path"));
                }
                Address::Serial { path: path.to_string(), baud }
            }
            _ => return Err(bad("unknown protocol (udpin, udpout, tcpout, tcp, tcpin, serial)")),
        })
    }

    /// Stream transports need a decoder that keeps partial frames between reads; datagram
    /// transports decode every datagram on its own.
    pub fn is_stream(&self) -> bool {
        !matches!(self, Address::UdpIn(_) | Address::UdpOut(_))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_the_forms_tools_write() {
        assert_eq!(Address::parse("udpin:0.0.0.0:14540").unwrap(), Address::UdpIn("0.0.0.0:14540".into()));
        assert_eq!(Address::parse("udpout:10.0.0.2:14550").unwrap(), Address::UdpOut("10.0.0.2:14550".into()));
        assert_eq!(Address::parse("tcp:127.0.0.1:5760").unwrap(), Address::TcpOut("127.0.0.1:5760".into()));
        assert_eq!(Address::parse("tcpout:127.0.0.1:5760").unwrap(), Address::TcpOut("127.0.0.1:5760".into()));
        assert_eq!(Address::parse("tcpin:0.0.0.0:5760").unwrap(), Address::TcpIn("0.0.0.0:5760".into()));
        assert_eq!(
            Address::parse("serial:/dev/ttyACM0:57600").unwrap(),
            Address::Serial { path: "/dev/ttyACM0".into(), baud: 57600 }
        );
        assert!(Address::parse("serial:/dev/ttyS0:fast").is_err());
        assert!(Address::parse("udpin:0.0.0.0").is_err());
        assert!(Address::parse("carrier-pigeon:1:2").is_err());
        assert!(Address::parse("udpout:host:99999").is_err());
        assert!(!Address::parse("udpin:0.0.0.0:1").unwrap().is_stream());
        assert!(Address::parse("tcpin:0.0.0.0:1").unwrap().is_stream());
    }
}
