//! Where a link's bytes come from: the fish's serial port in service, an
//! in-memory pipe in the link's unit tests (which then run in virtual time).

use tokio::io::{AsyncRead, AsyncWrite};
use tokio_serial::{SerialPortBuilderExt, SerialStream};

/// Opens (and, after the port vanished, reopens) one fish's port.
pub(crate) trait PortOpener: Send + 'static {
    type Port: AsyncRead + AsyncWrite + Send + Unpin + 'static;

    /// The port, or why it cannot be opened, said for the operator (what to
    /// check, which process holds it).
    fn open(&mut self, path: &str, baud: u32) -> Result<Self::Port, String>;
}

/// A real serial port through tokio-serial: a radio on `/dev/ttyUSB0` or a
/// simulated fish's PTY.
pub(crate) struct SerialOpener;

impl PortOpener for SerialOpener {
    type Port = SerialStream;

    fn open(&mut self, path: &str, baud: u32) -> Result<SerialStream, String> {
        tokio_serial::new(path, baud)
            .open_native_async()
            .map_err(|e| crate::port_lock::explain_open_error(path, &e))
    }
}
