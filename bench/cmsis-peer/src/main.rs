//! `cmsis-peer`: sf-infer and the CMSIS-NN peer (`src/peer.rs`) on the same reacher network,
//! in one firmware, each decision timed with SysTick the way firmware-example times it
//! (`firmware-example/src/board`, compiled here as is). `bench/mcu.sh` runs it under
//! `qemu -icount shift=0`, where a tick is a fixed number of instructions.
//!
//! For every golden task it times the fold (`Model::fold_task`) and the peer's preparation of
//! it; for every (task, golden observation) it times sf-infer's folded and unfolded decision
//! and the peer's two decisions, then checks, untimed:
//! - the peer's trunk activations equal sf-infer's bit for bit (sf-infer's, through its own
//!   `psi` on `probe.sfb`: the same trunk under identity heads);
//! - the peer's int8 ψ equal `clamp(sf-infer's int16 ψ, −128, 127)` for all `P·A·d` rows,
//!   at the blob's head shifts (where this model's ψ all saturate int8) and at the shifts
//!   lowered by `PSI_DROP` (sf-infer's ψ from `scaled.sfb`, which mostly fit int8);
//! - the peer's folded outputs equal `requantize_s64(Σ_i v_ri·x̃_i + c_r, 2^14, 1 − E_r − k)`
//!   computed from sf-infer's folded rows and trunk, and that same value `Σ v·x̃ + c` rounds
//!   (`2^-E_r`, half away from zero) to sf-infer's folded Q of that row.
//!
//! Output, one line each over the UART: `P <board> <cmsis opt>`, `T <task> <fold ticks>
//! <peer prep ticks> <k>`, `D <task> <obs> <sf folded> <sf unfolded> <peer folded> <peer
//! unfolded> <same folded choice> <same unfolded choice>` (ticks, then 0/1), `X <what>` on a
//! failed check, `E <decisions> <failed checks> <int8-saturated ψ> <same, scaled> <same unfolded choice
//! with the scaled heads> <PSI_DROP>`; then it exits QEMU
//! (semihosting) with status 0, or 1 if a check failed.
#![no_std]
#![no_main]
#![deny(unsafe_code)]

#[allow(unsafe_code, dead_code)]
#[path = "../../../firmware-example/src/board/mod.rs"]
mod board;
#[allow(unsafe_code)]
mod cmsis;
mod peer;

/// The arrays and dims from build.rs.
#[allow(clippy::all)]
mod data {
    include!(concat!(env!("OUT_DIR"), "/peer_data.rs"));
}

use core::fmt::Write as _;

use cortex_m_rt::entry;
use data::*;
use sf_infer::peer_access::kernel_index;
use sf_infer::{Input, Model, Scratch};

static BLOB: &[u8] = include_bytes!(concat!(env!("OUT_DIR"), "/model.sfb"));
static PROBE: &[u8] = include_bytes!(concat!(env!("OUT_DIR"), "/probe.sfb"));
static SCALED: &[u8] = include_bytes!(concat!(env!("OUT_DIR"), "/scaled.sfb"));
const OPT: &str = include_str!(concat!(env!("OUT_DIR"), "/cmsis_opt.txt"));

#[cfg(feature = "board-mps2-an386")]
const BOARD: &str = "mps2-an386";
#[cfg(all(feature = "board-lm3s6965evb", not(feature = "board-mps2-an386")))]
const BOARD: &str = "lm3s6965evb";
#[cfg(all(
    feature = "board-microbit",
    not(any(feature = "board-mps2-an386", feature = "board-lm3s6965evb"))
))]
const BOARD: &str = "microbit";

/// `core::fmt` over the board's UART.
struct Out(board::Uart);

impl core::fmt::Write for Out {
    fn write_str(&mut self, s: &str) -> core::fmt::Result {
        embedded_io::Write::write_all(&mut self.0, s.as_bytes()).map_err(|_| core::fmt::Error)
    }
}

/// `x · 2^-e`, rounded half away from zero (sf-infer's folded rounding).
fn round_away(x: i64, e: i8) -> i64 {
    if e <= 0 {
        return x << (-i32::from(e));
    }
    let half = 1i64 << (e - 1);
    let q = (x.unsigned_abs() + half.unsigned_abs()) >> e;
    if x < 0 {
        -(q as i64)
    } else {
        q as i64
    }
}

/// Ends the QEMU run with `status` (semihosting SYS_EXIT).
fn exit(status: u32) -> ! {
    // ADP_Stopped_ApplicationExit (exit 0) or ADP_Stopped_RunTimeErrorUnknown (exit 1).
    let reason: u32 = if status == 0 { 0x2_0026 } else { 0x2_0023 };
    #[allow(unsafe_code)]
    // SAFETY: a semihosting SYS_EXIT request (r0 = 0x18, r1 = the reason), as board::halt
    // makes it; QEMU runs with semihosting enabled. It touches no memory.
    unsafe {
        core::arch::asm!("bkpt 0xab", in("r0") 0x18u32, in("r1") reason, options(nomem, nostack, preserves_flags));
    }
    board::halt()
}

/// The untimed checks of one decision; returns the failed ones (each reported), the count of
/// sf-infer ψ outside int8 (blob and scaled shifts) and whether the peer's unfolded decision
/// with the scaled heads is sf-infer's (action, policy).
#[allow(clippy::too_many_arguments)]
fn check(
    out: &mut Out,
    model: &Model<'_>,
    probe: &Model<'_>,
    scaled: &Model<'_>,
    obs: &[i16; INPUTS],
    folded: &peer::Folded,
    p: &peer::PeerFold,
    b: &mut peer::Buffers,
    task: usize,
    o: usize,
) -> (u32, [u32; 2], u32) {
    let (Model::Mlp(mlp), Model::Mlp(pm), Model::Mlp(sm)) = (model, probe, scaled) else {
        return (1, [0; 2], 0);
    };
    let Ok(sf_task) = model.task(&TASKS[task]) else { return (1, [0; 2], 0) };
    let mut scratch = Scratch::<SCRATCH_W>::new();
    let mut fail = 0;
    let mut report = |what: &str, i: usize| {
        let _ = writeln!(out, "X {what} task {task} obs {o} row {i}");
        fail += 1;
    };
    // Trunk: sf-infer's x − zp2 through the probe's identity heads, against the peer's.
    let mut x = [0i16; H2];
    let per = H2 / pm.actions();
    for (a, chunk) in x.chunks_exact_mut(per).enumerate() {
        if pm.psi(0, obs, a, &mut scratch, chunk).is_err() {
            report("probe psi", a);
        }
    }
    // The peer's buffers hold its last (folded) decision's trunk.
    for (i, (&sf, &pe)) in x.iter().zip(&b.x2).enumerate() {
        if sf != i16::from(pe) - i16::from(ZP2) {
            report("trunk", i);
        }
    }
    // Unfolded heads, at the blob's shifts (int8 ψ saturate) and at the scaled ones.
    let mut saturated = [0u32; 2];
    let mut psi = [0i16; FEATURES];
    let mut same_scaled = 0;
    for (scaled, m) in [(false, mlp), (true, sm)] {
        let choice = peer::decide_unfolded(obs, &TASKS[task], scaled, b);
        for r in 0..FOLD_R {
            let (j, a) = (r / ACTIONS, r % ACTIONS);
            if m.psi(j, obs, a, &mut scratch, &mut psi).is_err() {
                report("sf psi", r);
            }
            for (k, &s) in psi.iter().enumerate() {
                let pe = b.psi.get(r * FEATURES + k).copied().unwrap_or(0);
                saturated[usize::from(scaled)] += u32::from(!(-128..=127).contains(&s));
                if i16::from(pe) != s.clamp(-128, 127) {
                    report(if scaled { "psi scaled" } else { "psi" }, r * FEATURES + k);
                }
            }
        }
        if scaled {
            let sf = model.gpi(Input::Observation(obs), &sf_task, &mut scratch);
            same_scaled = u32::from(
                matches!((sf, choice), (Ok(d), Some(c)) if d.action == c.action && d.policy == c.policy),
            );
        }
    }
    // Folded rows.
    let _ = peer::decide_folded(obs, p, b);
    let mut q = [0i64; ACTIONS];
    for j in 0..FOLD_R / ACTIONS {
        if model.q_values_folded(j, Input::Observation(obs), folded, &mut scratch, &mut q).is_err() {
            report("sf q folded", j);
        }
        for (a, &want) in q.iter().enumerate() {
            let r = j * ACTIONS + a;
            let Ok((v, c, e)) = folded.folded_row(r, FOLD_R, H2) else {
                report("folded row", r);
                continue;
            };
            let dot = x
                .iter()
                .enumerate()
                .map(|(i, &x)| i64::from(v.get(kernel_index(i, H2)).copied().unwrap_or(0)) * i64::from(x));
            let pre = dot.sum::<i64>() + c;
            if round_away(pre, e) != want {
                report("folded reference", r);
            }
            let cmsis = peer::requantize_s64_ref(pre, p.shift[r]).clamp(-32768, 32767);
            if i32::from(b.q16[r]) != cmsis {
                report("folded peer", r);
            }
        }
    }
    (fail, saturated, same_scaled)
}

#[entry]
fn main() -> ! {
    let board::Board { uart, ticks } = board::Board::init();
    let mut out = Out(uart);
    let _ = writeln!(out, "P {BOARD} {}", OPT.trim());
    let (Ok(model), Ok(probe), Ok(scaled)) =
        (Model::from_bytes(BLOB), Model::from_bytes(PROBE), Model::from_bytes(SCALED))
    else {
        let _ = writeln!(out, "X blob");
        exit(1)
    };
    let mut scratch = Scratch::<SCRATCH_W>::new();
    let mut folded = peer::Folded::new();
    let mut prep = peer::PeerFold::new();
    let mut bufs = peer::Buffers::new();
    let (mut decisions, mut failed, mut saturated, mut same_scaled) = (0u32, 0u32, [0u32; 2], 0u32);
    for (t, w) in TASKS.iter().enumerate() {
        let Ok(task) = model.task(w) else { exit(1) };
        let (r, fold_ticks) = ticks.measure(|| model.fold_task(&task, &mut folded));
        let (p, prep_ticks) = ticks.measure(|| peer::prepare(&folded, &mut prep));
        if r.is_err() || p.is_none() {
            let _ = writeln!(out, "X fold task {t}");
            exit(1)
        }
        let _ = writeln!(out, "T {t} {fold_ticks} {prep_ticks} {}", prep.k);
        for (o, obs) in OBS.iter().enumerate() {
            let input = Input::Observation(obs);
            let (sf_f, t_sf_f) = ticks.measure(|| model.gpi_folded(input, &folded, &mut scratch));
            let (sf_u, t_sf_u) = ticks.measure(|| model.gpi(input, &task, &mut scratch));
            let (pe_u, t_pe_u) = ticks.measure(|| peer::decide_unfolded(obs, w, false, &mut bufs));
            let (pe_f, t_pe_f) = ticks.measure(|| peer::decide_folded(obs, &prep, &mut bufs));
            let (Ok(sf_f), Ok(sf_u), Some(pe_f), Some(pe_u)) = (sf_f, sf_u, pe_f, pe_u) else {
                let _ = writeln!(out, "X decision task {t} obs {o}");
                exit(1)
            };
            let same = |a: u8, p: u8, b: &peer::Choice| u8::from(a == b.action && p == b.policy);
            let _ = writeln!(
                out,
                "D {t} {o} {t_sf_f} {t_sf_u} {t_pe_f} {t_pe_u} {} {}",
                same(sf_f.action, sf_f.policy, &pe_f),
                same(sf_u.action, sf_u.policy, &pe_u)
            );
            let (f, s, same) = check(&mut out, &model, &probe, &scaled, obs, &folded, &prep, &mut bufs, t, o);
            decisions += 1;
            failed += f;
            saturated[0] += s[0];
            saturated[1] += s[1];
            same_scaled += same;
        }
    }
    let _ =
        writeln!(out, "E {decisions} {failed} {} {} {same_scaled} {PSI_DROP}", saturated[0], saturated[1]);
    exit(u32::from(failed != 0))
}
