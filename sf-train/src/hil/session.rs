//! One conversation with the device: requests, their expected answers, and the errors and
//! timeouts met on the way.

use std::time::{Duration, Instant};

use sf_infer::wire::{DeviceMsg, HostMsg};

use super::link::{Incoming, Link};
use crate::quant::choice::Choice;

/// The host's side of the link, with what went wrong so far.
pub struct Session {
    pub(super) link: Link,
    pub(super) timeout: Duration,
    pub(super) timeouts: usize,
    pub(super) errors: Vec<String>,
}

impl Session {
    /// A session on `link` that waits `timeout` for each answer.
    pub fn new(link: Link, timeout: Duration) -> Session {
        Session { link, timeout, timeouts: 0, errors: Vec::new() }
    }

    /// The next message that is not an `Error`; errors are counted.
    pub fn expect(&mut self, what: &str) -> anyhow::Result<DeviceMsg> {
        let deadline = Instant::now() + self.timeout;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            match self.link.recv(left)? {
                None => {
                    self.timeouts += 1;
                    anyhow::bail!("timed out after {:?} waiting for {what}", self.timeout);
                }
                Some(Incoming::Msg(DeviceMsg::Error { seq, code })) => {
                    self.errors.push(format!("{}@{seq}", sf_infer::Error::code_name(code)));
                }
                Some(Incoming::Msg(m)) => return Ok(m),
                Some(Incoming::BadFrame(e)) => anyhow::bail!("the device sent an unreadable frame ({e})"),
                Some(Incoming::OtherProtocol(v)) => return Err(Incoming::protocol_error(v)),
            }
        }
    }

    /// Ping until Pong, absorbing the device's answers to whatever came before.
    pub(super) fn resync(&mut self) -> anyhow::Result<()> {
        self.link.send(&HostMsg::Ping)?;
        loop {
            if self.expect("Pong")? == DeviceMsg::Pong {
                return Ok(());
            }
        }
    }

    pub(super) fn set_task(&mut self, w: &[i16]) -> anyhow::Result<u32> {
        let w = heapless::Vec::from_slice(w).map_err(|_| anyhow::anyhow!("w longer than the wire allows"))?;
        self.link.send(&HostMsg::SetTask { w })?;
        match self.expect("TaskSet")? {
            DeviceMsg::TaskSet { ticks } => Ok(ticks),
            other => anyhow::bail!("expected TaskSet, got {other:?}"),
        }
    }

    /// The device's decision for `obs` (an `Action` or a `ContinuousAction`) and its ticks.
    pub(super) fn observe(&mut self, seq: u32, obs: &[i16]) -> anyhow::Result<(Choice, u32)> {
        let obs = heapless::Vec::from_slice(obs).map_err(|_| anyhow::anyhow!("observation too long"))?;
        self.link.send(&HostMsg::Observe { seq, obs })?;
        let msg = self.expect("Action")?;
        match Choice::from_device(&msg) {
            Some((s, choice, ticks)) if s == seq => Ok((choice, ticks)),
            _ => anyhow::bail!("expected Action for seq {seq}, got {msg:?}"),
        }
    }

    pub(super) fn set_mode(&mut self, folded: bool) -> anyhow::Result<()> {
        self.link.send(&HostMsg::SetMode { folded })?;
        match self.expect("Pong")? {
            DeviceMsg::Pong => Ok(()),
            other => anyhow::bail!("expected Pong after SetMode, got {other:?}"),
        }
    }
}
