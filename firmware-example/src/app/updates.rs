//! Update messages in the protocol loop: handled in the session ([`update`]), or, in a build
//! that checks signatures (`sf_signed`: feature `signed` on a build that takes updates),
//! `BeginUpdate` and `Commit` between two sessions ([`begin`], [`commit`]), so that the
//! verifier's stack takes the place of the decision buffers instead of adding to them.

use sf_infer::update::{Done, Updater};
use sf_infer::wire::{DeviceMsg, HostMsg, SEQ_UNKNOWN};
use sf_infer::{Error, FoldedTask, Model, Task};

#[cfg(sf_signed)]
use super::Link;
use super::{own_crc, Platform, Reply, Serving, BUFFERS, FOLD_R, FOLD_V};

/// The update message that ended a session (its fields only: a whole `HostMsg` is a chunk's
/// size, which would stay in [`serve`]'s frame). None without feature `signed`.
pub(super) enum Pause {
    #[cfg(sf_signed)]
    Begin { len: u32, crc: u32, seq: u32 },
    #[cfg(sf_signed)]
    Commit,
}

/// How the next session starts: the task to fold for the serving model, and the answer to the
/// message that ended the last session (feature `signed`).
#[cfg(sf_signed)]
pub(super) struct Resume {
    pub(super) task: Option<Task>,
    pub(super) answer: Option<Answer>,
}

/// Nothing to carry: without feature `signed` a session never ends. Its methods are constant,
/// so the code for a resumed session is compiled away, with its flash and stack.
#[cfg(not(sf_signed))]
pub(super) struct Resume;

#[cfg(not(sf_signed))]
impl Resume {
    pub(super) const fn new() -> Resume {
        Resume
    }

    pub(super) fn take_task(&mut self) -> Option<Task> {
        None
    }

    pub(super) fn take_answer(&mut self) -> Option<Answer> {
        None
    }
}

#[cfg(sf_signed)]
impl Resume {
    pub(super) const fn new() -> Resume {
        Resume { task: None, answer: None }
    }

    pub(super) fn take_task(&mut self) -> Option<Task> {
        self.task.take()
    }

    pub(super) fn take_answer(&mut self) -> Option<Answer> {
        self.answer.take()
    }
}

/// The answer to a `BeginUpdate` or a `Commit`, in few bytes (a [`DeviceMsg`] is larger, and
/// this waits in [`serve`]'s frame). Never made without feature `signed`.
#[derive(Clone, Copy)]
#[cfg_attr(not(sf_signed), allow(dead_code))]
pub(super) enum Answer {
    Ack(u32),
    Committed { slot_seq: u32, blob_crc: u32 },
    Refused(Error),
}

impl Answer {
    /// The message, once the next session knows whether the task is kept.
    pub(super) fn reply(self, task_kept: bool) -> Reply {
        match self {
            Answer::Ack(offset) => Ok(DeviceMsg::Ack { offset }),
            Answer::Committed { slot_seq, blob_crc } => {
                Ok(DeviceMsg::Committed { slot_seq, blob_crc, task_kept })
            }
            Answer::Refused(e) => Err((SEQ_UNKNOWN, e)),
        }
    }
}

/// A `BeginUpdate`, between two sessions: the updater finds the serving slot and verifies it
/// for its version, the floor of the update's.
#[cfg(sf_signed)]
#[inline(never)]
pub(super) fn begin<P: Platform>(link: &mut Link, len: u32, crc: u32, seq: u32, platform: &mut P) -> Answer {
    match step(&mut link.updater, &HostMsg::BeginUpdate { len, crc, seq }, platform) {
        Ok(Done::Ack(offset)) => Answer::Ack(offset),
        Ok(_) => Answer::Refused(Error::FrameMalformed),
        Err((_, e)) => Answer::Refused(e),
    }
}

/// One update message. After a `Commit` (handled here without feature `signed`, by [`commit`]
/// with it) the slot just written is validated again and served (it has the highest seq, so it
/// is boot's choice), and the task is folded again for it if its dims and `w` format are the old
/// model's; otherwise the task is dropped (`task_kept: false`, `Observe` answers `NoTask` until
/// the next `SetTask`).
///
/// Not inlined: its frame (a model, headers, the update's flash calls) is then on the stack only
/// while an update message is handled, not under every decision in `serve`.
#[inline(never)]
pub(super) fn update<P: Platform>(
    msg: &HostMsg,
    updater: &mut Updater,
    serving: &mut Serving,
    folded: &mut FoldedTask<FOLD_V, FOLD_R>,
    platform: &mut P,
) -> Reply {
    match step(updater, msg, platform)? {
        Done::Ack(offset) => Ok(DeviceMsg::Ack { offset }),
        Done::Aborted => Ok(DeviceMsg::Pong),
        // With `signed`, a `Commit` never reaches here: [`commit`] takes it between sessions,
        // and this frame stays as small as a chunk's write needs.
        #[cfg(sf_signed)]
        Done::Committed { .. } => {
            let _ = (serving, folded);
            Err((SEQ_UNKNOWN, Error::FrameMalformed))
        }
        #[cfg(not(sf_signed))]
        Done::Committed { slot, header } => {
            let (model, blob, slot_seq) = match platform.model_in(slot, header) {
                Ok(found) => found,
                _ => return Err((SEQ_UNKNOWN, Error::FlashError)),
            };
            let old = serving.model.replace(model);
            let task = folded.task().copied().filter(|_| serving.task_set && same_w(old, &model));
            serving.task_set = match task {
                Some(t) => model.fold_task(&t, folded).is_ok(),
                None => false,
            };
            Ok(DeviceMsg::Committed { slot_seq, blob_crc: own_crc(blob), task_kept: serving.task_set })
        }
    }
}

/// Whether a task of `old` is one of `new`'s: the same features and `w` format.
fn same_w(old: Option<Model<'_>>, new: &Model<'_>) -> bool {
    old.is_some_and(|o| o.features() == new.features() && o.w_frac_bits() == new.w_frac_bits())
}

/// Hands `msg` to the updater, on this build's slots.
fn step<P: Platform>(updater: &mut Updater, msg: &HostMsg, platform: &mut P) -> Result<Done, (u32, Error)> {
    let Some(slots) = platform.slots() else { return Err((SEQ_UNKNOWN, Error::UpdateUnsupported)) };
    match updater.step(slots, &BUFFERS, msg) {
        Some(Ok(done)) => Ok(done),
        Some(Err(e)) => Err((SEQ_UNKNOWN, e)),
        None => Err((SEQ_UNKNOWN, Error::FrameMalformed)),
    }
}

/// A `Commit`, between two sessions (feature `signed`): the updater verifies the new slot's
/// signature before it writes the header, and the model swaps as in [`update`]; the next
/// session folds the task again, or drops it. A refused commit keeps the old model and its
/// task.
///
/// Not inlined: its frame (a model, headers, the verifier) is on the stack only here.
#[cfg(sf_signed)]
#[inline(never)]
pub(super) fn commit<P: Platform>(link: &mut Link, platform: &mut P) {
    let committed = match step(&mut link.updater, &HostMsg::Commit, platform) {
        Ok(Done::Committed { slot, header }) => {
            platform.model_in(slot, header).map_err(|_| Error::FlashError)
        }
        Ok(_) => Err(Error::FrameMalformed),
        Err((_, e)) => Err(e),
    };
    link.resume.answer = Some(match committed {
        Ok((model, blob, slot_seq)) => {
            let old = link.serving.model.replace(model);
            if !same_w(old, &model) {
                link.resume.task = None;
            }
            Answer::Committed { slot_seq, blob_crc: own_crc(blob) }
        }
        Err(e) => Answer::Refused(e),
    });
}
