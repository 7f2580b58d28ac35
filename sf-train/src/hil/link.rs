//! The serial link to a firmware running under QEMU: the UART is QEMU's stdio, framed with
//! [`sf_infer::wire`].

use std::io::{Read, Write};
use std::process::{Child, ChildStdin, Command, Stdio};
use std::sync::mpsc::{channel, Receiver, RecvTimeoutError};
use std::time::Duration;

use anyhow::Context;
use sf_infer::wire::{decode, encode, DeviceMsg, FrameReader, HostMsg, Push, MAX_FRAME};

/// What arrived from the device.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Incoming {
    /// A valid message.
    Msg(DeviceMsg),
    /// A frame the host could not decode (the device should never send one).
    BadFrame(sf_infer::Error),
}

/// A running QEMU with its UART.
pub struct Link {
    child: Child,
    stdin: ChildStdin,
    rx: Receiver<Incoming>,
    stderr: std::sync::Arc<std::sync::Mutex<String>>,
}

impl Link {
    /// Starts `qemu-system-arm` with `args` and the UART on pipes.
    pub fn spawn(args: &[String]) -> anyhow::Result<Link> {
        let mut child = Command::new("qemu-system-arm")
            .args(args)
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .context("starting qemu-system-arm (install it: apt-get install -y qemu-system-arm)")?;
        let stdin = child.stdin.take().context("qemu stdin")?;
        let mut stdout = child.stdout.take().context("qemu stdout")?;
        let mut err = child.stderr.take().context("qemu stderr")?;
        let (tx, rx) = channel();
        std::thread::spawn(move || {
            let mut reader = FrameReader::<MAX_FRAME>::new();
            let mut buf = [0u8; 256];
            while let Ok(n) = stdout.read(&mut buf) {
                if n == 0 {
                    break;
                }
                for &b in &buf[..n] {
                    let item = match reader.push(b) {
                        Push::Pending => continue,
                        Push::Overflow => Incoming::BadFrame(sf_infer::Error::FrameOverflow),
                        Push::Frame(f) => match decode::<DeviceMsg>(f) {
                            Ok(m) => Incoming::Msg(m),
                            Err(e) => Incoming::BadFrame(e),
                        },
                    };
                    if tx.send(item).is_err() {
                        return;
                    }
                }
            }
        });
        let stderr = std::sync::Arc::new(std::sync::Mutex::new(String::new()));
        let sink = stderr.clone();
        std::thread::spawn(move || {
            let mut s = String::new();
            let _ = err.read_to_string(&mut s);
            if let Ok(mut g) = sink.lock() {
                g.push_str(&s);
            }
        });
        Ok(Link { child, stdin, rx, stderr })
    }

    /// Sends one message.
    pub fn send(&mut self, msg: &HostMsg) -> anyhow::Result<()> {
        let mut buf = [0u8; MAX_FRAME];
        let frame = encode(msg, &mut buf).map_err(|e| anyhow::anyhow!("encoding {msg:?}: {e}"))?;
        self.send_raw(frame)
    }

    /// Sends raw bytes (fault injection).
    pub fn send_raw(&mut self, bytes: &[u8]) -> anyhow::Result<()> {
        self.stdin.write_all(bytes).context("writing to the device UART")?;
        self.stdin.flush().context("flushing the device UART")
    }

    /// The next incoming item, or `None` after `timeout`.
    pub fn recv(&mut self, timeout: Duration) -> anyhow::Result<Option<Incoming>> {
        match self.rx.recv_timeout(timeout) {
            Ok(m) => Ok(Some(m)),
            Err(RecvTimeoutError::Timeout) => Ok(None),
            Err(RecvTimeoutError::Disconnected) => {
                let status = self.child.try_wait().ok().flatten();
                std::thread::sleep(Duration::from_millis(50));
                let err = self.stderr.lock().map(|s| s.clone()).unwrap_or_default();
                anyhow::bail!(
                    "the device closed its UART (QEMU exit {status:?}); QEMU stderr: {}",
                    err.trim()
                )
            }
        }
    }
}

impl Drop for Link {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}
