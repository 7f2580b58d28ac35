//! The protocol loop: frames in, GPI decisions out (spec: `docs/PROTOCOL.md`), and model
//! updates over the same link (`sf_infer::update`, `docs/PARTITION.md`).
//!
//! Written against `embedded_io` only, so a real HAL UART replaces the QEMU one without
//! touching this file. All working memory is here, sized at build time for the largest model the
//! board accepts (`build.rs` writes the constants, [`BUFFERS`]), and lives on the stack:
//! [`serve`], which never returns, holds the link's state, and each [`session`] the decision
//! buffers.

use embedded_io::{Read, Write};
use sf_infer::partition::{Buffers, SlotHeader, SlotId};
use sf_infer::update::{MappedFlash, Slots, Updater};
use sf_infer::wire::{
    decode, encode, DeviceMsg, FrameReader, HostMsg, Push, MAX_FRAME, PROTOCOL_VERSION, SEQ_UNKNOWN,
};
use sf_infer::{Error, FoldedTask, Input, Model, Scratch};

#[cfg(feature = "f32-baseline")]
use crate::baseline;

mod updates;
#[cfg(sf_signed)]
use updates::{begin, commit};
use updates::{update, Pause, Resume};

// FOLD_V, FOLD_R, SCRATCH_W: the buffers of this build (build.rs).
include!(concat!(env!("OUT_DIR"), "/model_dims.rs"));
// KEYS and KEYRING_MARK: the keys a slot must be signed by, set at build time (build.rs,
// SF_SIGNING_KEYS).
include!(concat!(env!("OUT_DIR"), "/keyring.rs"));

/// What a slot must be to be served: signed by one of [`KEYS`] (in a signed build), and a model
/// that fits the buffers below.
pub const BUFFERS: Buffers = Buffers {
    keys: KEYS,
    scratch_width: SCRATCH_W,
    fold_values: FOLD_V,
    fold_rows: FOLD_R,
    frame: MAX_FRAME,
};

/// The model to serve, its blob and its slot's sequence number (0 when embedded), or why
/// there is none.
pub type Found = Result<(Model<'static>, &'static [u8], u32), Error>;

/// Counters reported by `GetStats`.
#[derive(Default)]
struct Counters {
    frames_ok: u32,
    frames_bad: u32,
    decisions: u32,
}

/// What the device needs from its platform besides the UART.
pub trait Platform {
    /// Runs `f` and returns its result with the ticks it took.
    fn measure<T>(&mut self, f: impl FnOnce() -> T) -> (T, u32);
    /// The deepest stack use so far, in bytes.
    fn stack_peak_bytes(&self) -> u32;
    /// The flash of one slot.
    type Flash: MappedFlash;
    /// Both slots, writable, if this build takes updates over the link.
    fn slots(&mut self) -> Option<&mut Slots<Self::Flash>>;
    /// The model in `slot` alone, which an update has just committed with `header`: validated
    /// as boot validates it, but for the signature, which `Commit` verified on the same bytes.
    fn model_in(&self, slot: SlotId, header: SlotHeader) -> Found;
}

/// What serves: the model, and whether `folded` holds a task for it.
struct Serving {
    model: Option<Model<'static>>,
    task_set: bool,
}

fn send<U: Write>(uart: &mut U, msg: &DeviceMsg) {
    let mut buf = [0u8; MAX_FRAME];
    // Every DeviceMsg fits MAX_FRAME (the largest, ContinuousAction, is under 40 bytes), so encoding
    // cannot fail; a UART write error has nobody to be reported to and is dropped.
    if let Ok(frame) = encode(msg, &mut buf) {
        let _ = uart.write_all(frame);
        let _ = uart.flush();
    }
}

/// Serves the protocol forever on `uart` for the model `found` (validated, and checked to fit
/// [`BUFFERS`]).
///
/// Without a model, the reason is reported at boot as `Error { seq: 0, code }`; then `Ping`
/// is answered with `Pong` and every other request with `NoModel`: the device never runs a
/// corrupt model.
///
/// Frames are served by [`session`], which holds the decision buffers. In a build with feature
/// `signed`, a `BeginUpdate` or a `Commit` ends the session, because each checks a signature
/// (the serving slot's, for its version, and the new slot's; about 6 KiB of stack on the M0):
/// the check then takes the place of the folded task (about 5 KiB) instead of adding to it, and
/// the next session folds the task again (the same bytes: folding is a function of the model
/// and the task). Without `signed` the session never ends, and updates are handled in it.
pub fn serve<U: Read + Write, P: Platform>(found: Found, uart: &mut U, platform: &mut P) -> ! {
    let mut link = Link {
        counters: Counters::default(),
        serving: Serving { model: None, task_set: false },
        updater: Updater::new(),
        folded_mode: true,
        resume: Resume::new(),
    };
    hello(found, uart, &mut link.serving.model);
    // Without `signed`, `Pause` has no values: the session never returns.
    #[cfg(not(sf_signed))]
    match session(&mut link, uart, platform) {}
    #[cfg(sf_signed)]
    loop {
        match session(&mut link, uart, platform) {
            Pause::Begin { len, crc, seq } => {
                link.resume.answer = Some(begin(&mut link, len, crc, seq, platform))
            }
            Pause::Commit => commit(&mut link, platform),
        }
    }
}

/// Announces `found` on `uart`: `Ready`, or the reason there is no model.
fn hello<U: Write>(found: Found, uart: &mut U, model: &mut Option<Model<'static>>) {
    match found {
        Ok((m, blob, slot_seq)) => {
            send(uart, &ready(&m, blob, slot_seq));
            *model = Some(m);
        }
        Err(e) => send(uart, &DeviceMsg::Error { seq: SEQ_UNKNOWN, code: e.code() }),
    }
}

/// What outlives a session: the link's state and the model that serves.
struct Link {
    counters: Counters,
    serving: Serving,
    updater: Updater,
    folded_mode: bool,
    /// Between two sessions (kept here, not passed by value, so that no copy of it stays in
    /// [`serve`]'s frame under every decision).
    resume: Resume,
}

/// Serves frames; with feature `signed`, until a `BeginUpdate` or a `Commit` arrives, which it
/// returns, leaving the task then set (if any) in `link.resume`, to be folded again after it.
/// All decision memory (the folded task and the scratch) lives in this frame.
///
/// Not inlined with `signed`: its frame must be off the stack while [`serve`] handles those two.
#[cfg_attr(sf_signed, inline(never))]
#[cfg_attr(not(sf_signed), inline(always))]
fn session<U: Read + Write, P: Platform>(link: &mut Link, uart: &mut U, platform: &mut P) -> Pause {
    let mut reader = FrameReader::<MAX_FRAME>::new();
    let mut folded = FoldedTask::<FOLD_V, FOLD_R>::new();
    let mut scratch = Scratch::<SCRATCH_W>::new();
    link.serving.task_set = false;
    let mut byte = [0u8; 1];
    let mut resumed_task = link.resume.take_task();
    loop {
        // The task kept over an update is folded again first, as a `SetTask` whose answer is
        // not sent: one call site of `handle` keeps it inlined here, where its frame overlaps
        // the rest, and one slot for the request, whichever its source, keeps a second one (a
        // chunk's size) off the frame under every decision.
        let quiet = resumed_task.is_some();
        let heard: Result<HostMsg, Error> = match resumed_task.take() {
            Some(t) => heapless::Vec::from_slice(t.w())
                .map(|w| HostMsg::SetTask { w })
                .map_err(|_| Error::TaskLengthMismatch),
            None => {
                if let Some(a) = link.resume.take_answer() {
                    answer(uart, &mut link.counters, a.reply(link.serving.task_set));
                }
                // Blocks until a byte arrives; a receive error (overrun) loses bytes, which the
                // frame's CRC then catches.
                if !matches!(uart.read(&mut byte), Ok(1)) {
                    continue;
                }
                match reader.push(byte[0]) {
                    Push::Pending => continue,
                    Push::Overflow => Err(Error::FrameOverflow),
                    Push::Frame(frame) => decode::<HostMsg>(frame),
                }
            }
        };
        let reply = match heard {
            Err(e) => {
                // A corrupt chunk ends here (the frame's CRC): it is not written, and the host
                // sends it again at the same offset.
                link.updater.idle_frame();
                Err((SEQ_UNKNOWN, e))
            }
            #[cfg(sf_signed)]
            Ok(HostMsg::BeginUpdate { len, crc, seq }) => {
                link.resume.task = folded.task().copied().filter(|_| link.serving.task_set);
                return Pause::Begin { len, crc, seq };
            }
            #[cfg(sf_signed)]
            Ok(HostMsg::Commit) => {
                link.resume.task = folded.task().copied().filter(|_| link.serving.task_set);
                return Pause::Commit;
            }
            Ok(msg) if is_update(&msg) => {
                update(&msg, &mut link.updater, &mut link.serving, &mut folded, platform)
            }
            Ok(msg) => {
                if !quiet {
                    link.updater.idle_frame();
                }
                match &link.serving.model {
                    None if matches!(msg, HostMsg::Ping) => Ok(DeviceMsg::Pong),
                    None => Err((seq_of(&msg), Error::NoModel)),
                    Some(m) => {
                        let task_set = &mut link.serving.task_set;
                        let (s, mode, c) = (&mut scratch, &mut link.folded_mode, &mut link.counters);
                        handle(m, msg, &mut folded, task_set, s, mode, c, platform)
                    }
                }
            }
        };
        if !quiet {
            answer(uart, &mut link.counters, reply);
        }
    }
}

/// Sends `reply`, counting it.
fn answer<U: Write>(uart: &mut U, counters: &mut Counters, reply: Reply) {
    match reply {
        Ok(msg) => {
            counters.frames_ok = counters.frames_ok.wrapping_add(1);
            send(uart, &msg);
        }
        Err((seq, e)) => {
            counters.frames_bad = counters.frames_bad.wrapping_add(1);
            send(uart, &DeviceMsg::Error { seq, code: e.code() });
        }
    }
}

/// The blob's own CRC, its last four bytes (what `Ready` reports).
fn own_crc(blob: &[u8]) -> u32 {
    match blob.get(blob.len().saturating_sub(4)..) {
        Some(&[a, b, c, d]) => u32::from_le_bytes([a, b, c, d]),
        _ => 0,
    }
}

fn ready(m: &Model<'_>, blob: &[u8], slot_seq: u32) -> DeviceMsg {
    let crc = own_crc(blob);
    let inputs = m.observation_len().unwrap_or(0);
    DeviceMsg::Ready {
        protocol: PROTOCOL_VERSION,
        kind: m.kind().code(),
        policies: m.policies() as u8,
        actions: m.actions() as u8,
        features: m.features() as u8,
        inputs: inputs as u8,
        blob_crc: crc,
        slot_seq,
    }
}

fn is_update(msg: &HostMsg) -> bool {
    matches!(msg, HostMsg::BeginUpdate { .. } | HostMsg::Chunk { .. } | HostMsg::Commit | HostMsg::Abort)
}

fn seq_of(msg: &HostMsg) -> u32 {
    match msg {
        HostMsg::Observe { seq, .. } => *seq,
        _ => SEQ_UNKNOWN,
    }
}

type Reply = Result<DeviceMsg, (u32, Error)>;

#[allow(clippy::too_many_arguments)]
fn handle<P: Platform>(
    model: &Model<'static>,
    msg: HostMsg,
    folded: &mut FoldedTask<FOLD_V, FOLD_R>,
    task_set: &mut bool,
    scratch: &mut Scratch<SCRATCH_W>,
    folded_mode: &mut bool,
    counters: &mut Counters,
    platform: &mut P,
) -> Reply {
    match msg {
        HostMsg::Ping => Ok(DeviceMsg::Pong),
        HostMsg::SetMode { folded } => {
            *folded_mode = folded;
            Ok(DeviceMsg::Pong)
        }
        HostMsg::GetStats => Ok(DeviceMsg::Stats {
            stack_peak_bytes: platform.stack_peak_bytes(),
            frames_ok: counters.frames_ok,
            frames_bad: counters.frames_bad,
            decisions: counters.decisions,
        }),
        HostMsg::SetTask { w } => {
            let task = model.task(&w).map_err(|e| (SEQ_UNKNOWN, e))?;
            // On error `folded` keeps the previous task (sf-infer checks before writing).
            let (result, ticks) = platform.measure(|| model.fold_task(&task, folded));
            result.map_err(|e| (SEQ_UNKNOWN, e))?;
            *task_set = true;
            Ok(DeviceMsg::TaskSet { ticks })
        }
        // After an update to a model of other dims, `folded` still holds the old model's task.
        HostMsg::Observe { seq, .. } if !*task_set => Err((seq, Error::NoTask)),
        HostMsg::Observe { seq, obs } => {
            let input = match model.observation_len() {
                // A tabular model takes the state index as the single observation value.
                None => match obs.as_slice() {
                    [s] => Input::State(u32::from(*s as u16)),
                    _ => return Err((seq, Error::InputLengthMismatch)),
                },
                Some(_) => Input::Observation(&obs),
            };
            // A continuous model (feature `continuous`) answers with its action in the box.
            #[cfg(feature = "continuous")]
            if model.kind() == sf_infer::ModelKind::Continuous {
                let (decision, ticks) = platform.measure(|| {
                    if *folded_mode {
                        model.decide_continuous_folded(input, folded, scratch)
                    } else {
                        match folded.task() {
                            Some(task) => model.decide_continuous(input, task, scratch),
                            None => Err(Error::NoTask),
                        }
                    }
                });
                let d = decision.map_err(|e| (seq, e))?;
                counters.decisions = counters.decisions.wrapping_add(1);
                let (action, policy, q, eps_argmax) = (d.action, d.policy, d.q, d.eps_argmax);
                return Ok(DeviceMsg::ContinuousAction { seq, action, policy, q, eps_argmax, ticks });
            }
            // Feature `f32-baseline`: every decision, in either mode, is the f32 network's.
            #[cfg(feature = "f32-baseline")]
            let (decision, ticks) = {
                let _ = (scratch, folded_mode);
                platform.measure(|| baseline::gpi(model, input, folded.task()))
            };
            #[cfg(not(feature = "f32-baseline"))]
            let (decision, ticks) = platform.measure(|| {
                if *folded_mode {
                    model.gpi_folded(input, folded, scratch)
                } else {
                    match folded.task() {
                        Some(task) => model.gpi(input, task, scratch),
                        None => Err(Error::NoTask),
                    }
                }
            });
            let d = decision.map_err(|e| (seq, e))?;
            counters.decisions = counters.decisions.wrapping_add(1);
            Ok(DeviceMsg::Action { seq, action: d.action, policy: d.policy, q: d.q, ticks })
        }
        // `serve` hands update messages to `update`.
        HostMsg::BeginUpdate { .. } | HostMsg::Chunk { .. } | HostMsg::Commit | HostMsg::Abort => {
            Err((SEQ_UNKNOWN, Error::FrameMalformed))
        }
    }
}
