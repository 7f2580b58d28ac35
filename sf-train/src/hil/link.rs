//! The serial link to a device, framed with [`sf_infer::wire`]: the UART of a firmware under
//! QEMU (its stdio, [`Link::spawn`], or a pseudo-terminal, [`Link::spawn_pty`]), or a real
//! serial port ([`Link::open_port`], through the `serialport` crate).

use std::io::{BufRead, BufReader, Read, Write};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc::{channel, Receiver, RecvTimeoutError, Sender};
use std::time::Duration;

use anyhow::Context;
use sf_infer::wire::{
    decode, encode, ready_protocol, DeviceMsg, FrameReader, HostMsg, Push, MAX_FRAME, PROTOCOL_VERSION,
};

/// What arrived from the device.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Incoming {
    /// A valid message.
    Msg(DeviceMsg),
    /// A frame the host could not decode (the device should never send one).
    BadFrame(sf_infer::Error),
    /// A `Ready` of another protocol version than this host's ([`PROTOCOL_VERSION`]).
    OtherProtocol(u16),
}

impl Incoming {
    /// The error for an `OtherProtocol`, naming both versions.
    pub fn protocol_error(device: u16) -> anyhow::Error {
        anyhow::anyhow!(
            "the device speaks serial protocol version {device}, this host version {PROTOCOL_VERSION}: \
             flash a firmware built from the same tree as this sf-train (docs/PROTOCOL.md)"
        )
    }
}

/// A device's UART: QEMU's, or a serial port.
pub struct Link {
    child: Option<Child>,
    tx: Box<dyn Write + Send>,
    rx: Receiver<Incoming>,
    stderr: std::sync::Arc<std::sync::Mutex<String>>,
}

/// Reads `input` to its end, decoding frames into `tx`. Read timeouts (a serial port's) are
/// retried.
fn read_frames(mut input: impl Read, tx: Sender<Incoming>) {
    let mut reader = FrameReader::<MAX_FRAME>::new();
    let mut buf = [0u8; 256];
    loop {
        let n = match input.read(&mut buf) {
            Ok(0) => break,
            Ok(n) => n,
            Err(e) if matches!(e.kind(), std::io::ErrorKind::TimedOut | std::io::ErrorKind::Interrupted) => {
                continue
            }
            Err(_) => break,
        };
        for &b in &buf[..n] {
            let item = match reader.push(b) {
                Push::Pending => continue,
                Push::Overflow => Incoming::BadFrame(sf_infer::Error::FrameOverflow),
                Push::Frame(f) => {
                    let copy = f.to_vec();
                    match decode::<DeviceMsg>(f) {
                        Ok(DeviceMsg::Ready { protocol, .. }) if protocol != PROTOCOL_VERSION => {
                            Incoming::OtherProtocol(protocol)
                        }
                        Ok(m) => Incoming::Msg(m),
                        Err(e) => match ready_protocol(&mut copy.clone()) {
                            Some(v) if v != PROTOCOL_VERSION => Incoming::OtherProtocol(v),
                            _ => Incoming::BadFrame(e),
                        },
                    }
                }
            };
            if tx.send(item).is_err() {
                return;
            }
        }
    }
}

impl Link {
    /// Opens a serial port (`/dev/ttyACM0`, a pseudo-terminal, ...) at `baud`, 8N1.
    pub fn open_port(path: &str, baud: u32) -> anyhow::Result<Link> {
        let port = serialport::new(path, baud)
            .timeout(Duration::from_millis(100))
            .open_native()
            .with_context(|| format!("--port {path}: opening the serial port at --baud {baud}"))?;
        let input = port.try_clone_native().with_context(|| format!("--port {path}: a second handle"))?;
        let (tx, rx) = channel();
        std::thread::spawn(move || read_frames(input, tx));
        let stderr = std::sync::Arc::new(std::sync::Mutex::new(String::new()));
        Ok(Link { child: None, tx: Box::new(port), rx, stderr })
    }

    /// Starts `qemu-system-arm` with `args`, whose `-serial stdio` is replaced by
    /// `-serial pty`, and opens the pseudo-terminal QEMU names through [`Link::open_port`]:
    /// the path a real device's port takes. Returns the link and the pty's path.
    pub fn spawn_pty(args: &[String], baud: u32) -> anyhow::Result<(Link, String)> {
        let args: Vec<String> =
            args.iter().map(|a| if a == "stdio" { "pty".to_string() } else { a.clone() }).collect();
        let mut child = Command::new("qemu-system-arm")
            .args(&args)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .context("starting qemu-system-arm (install it: apt-get install -y qemu-system-arm)")?;
        // QEMU announces the pty: "char device redirected to /dev/pts/N (label serial0)".
        let (ptx, prx) = channel();
        for out in [
            child.stdout.take().map(|o| Box::new(o) as Box<dyn Read + Send>),
            child.stderr.take().map(|e| Box::new(e) as Box<dyn Read + Send>),
        ]
        .into_iter()
        .flatten()
        {
            let ptx = ptx.clone();
            std::thread::spawn(move || {
                for line in BufReader::new(out).lines().map_while(Result::ok) {
                    if let Some(p) = line.split_whitespace().find(|w| w.starts_with("/dev/pts/")) {
                        let _ = ptx.send(p.to_string());
                    }
                }
            });
        }
        let path = match prx.recv_timeout(Duration::from_secs(10)) {
            Ok(p) => p,
            Err(_) => {
                let _ = child.kill();
                anyhow::bail!("QEMU named no pty for -serial pty within 10 s");
            }
        };
        let mut link = Link::open_port(&path, baud)?;
        link.child = Some(child);
        Ok((link, path))
    }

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
        let stdout = child.stdout.take().context("qemu stdout")?;
        let mut err = child.stderr.take().context("qemu stderr")?;
        let (tx, rx) = channel();
        std::thread::spawn(move || read_frames(stdout, tx));
        let stderr = std::sync::Arc::new(std::sync::Mutex::new(String::new()));
        let sink = stderr.clone();
        std::thread::spawn(move || {
            let mut s = String::new();
            let _ = err.read_to_string(&mut s);
            if let Ok(mut g) = sink.lock() {
                g.push_str(&s);
            }
        });
        Ok(Link { child: Some(child), tx: Box::new(stdin), rx, stderr })
    }

    /// Sends one message.
    pub fn send(&mut self, msg: &HostMsg) -> anyhow::Result<()> {
        let mut buf = [0u8; MAX_FRAME];
        let frame = encode(msg, &mut buf).map_err(|e| anyhow::anyhow!("encoding {msg:?}: {e}"))?;
        self.send_raw(frame)
    }

    /// Sends raw bytes (fault injection).
    pub fn send_raw(&mut self, bytes: &[u8]) -> anyhow::Result<()> {
        self.tx.write_all(bytes).context("writing to the device UART")?;
        self.tx.flush().context("flushing the device UART")
    }

    /// The next incoming item, or `None` after `timeout`.
    pub fn recv(&mut self, timeout: Duration) -> anyhow::Result<Option<Incoming>> {
        match self.rx.recv_timeout(timeout) {
            Ok(m) => Ok(Some(m)),
            Err(RecvTimeoutError::Timeout) => Ok(None),
            Err(RecvTimeoutError::Disconnected) => {
                let status = self.child.as_mut().and_then(|c| c.try_wait().ok().flatten());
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
        if let Some(c) = &mut self.child {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use sf_infer::wire::encode;

    /// A device of the previous protocol (2, before `ContinuousAction`) is named by its
    /// version, never misread; this host's own version passes.
    #[test]
    fn a_ready_of_another_protocol_version_is_named() {
        let ready = |protocol| DeviceMsg::Ready {
            protocol,
            kind: 1,
            policies: 4,
            actions: 9,
            features: 12,
            inputs: 6,
            blob_crc: 7,
            slot_seq: 0,
        };
        let mut bytes = Vec::new();
        for p in [PROTOCOL_VERSION - 1, PROTOCOL_VERSION] {
            let mut buf = [0u8; MAX_FRAME];
            bytes.extend_from_slice(encode(&ready(p), &mut buf).unwrap_or(&[]));
        }
        let (tx, rx) = channel();
        read_frames(&bytes[..], tx);
        let got: Vec<Incoming> = rx.try_iter().collect();
        assert_eq!(
            got,
            vec![Incoming::OtherProtocol(PROTOCOL_VERSION - 1), Incoming::Msg(ready(PROTOCOL_VERSION))]
        );
        let e = Incoming::protocol_error(2).to_string();
        assert!(e.starts_with("the device speaks serial protocol version 2, this host version 3"), "{e}");
    }
}
