//! Builds the CMSIS-NN peer and the data both sides run on.
//!
//! - Picks the board from the one `board-*` feature and copies firmware-example's `memory.x`
//!   for it into `OUT_DIR` (where cortex-m-rt's `link.x` looks).
//! - Compiles the unmodified CMSIS-NN subset in `CMSIS_NN` (default
//!   `../../../shared/peers/cmsis-nn`) with `arm-none-eabi-gcc` at `-$CMSIS_OPT` (O3 or Os,
//!   default O3) for the board's core into `libcmsisnn.a`.
//! - Reads the blob (`SF_BLOB`, default `../../models/reacher.sfb`) through `sf-infer` and
//!   writes `peer_data.rs`: the same int8 weights, int32 biases and per-channel multipliers and
//!   shifts as CMSIS-NN takes them (shifts widened to int32; the first layer's per-element
//!   input zero points folded into its bias, `b' = b − Σ_i W_ri·zp_i`, since CMSIS-NN takes one
//!   input offset per tensor), the golden observations and tasks (`SF_GOLDEN`, default
//!   `../../models/reacher.golden.json`), and `probe.sfb`: the blob's trunk under identity
//!   heads, so that `sf-infer`'s own `psi` returns its trunk activations `x − zp` exactly, and
//!   `scaled.sfb`: the model with its head shifts lowered by `PSI_DROP` (8), whose ψ fit int8.
use std::{env, fmt::Write as _, fs, path::PathBuf, process::Command};

use sf_infer::mlp::{HeadBits, TrunkLayout};
use sf_infer::writer::{write_mlp, DenseSpec, HiddenSpec, MlpSpec};
use sf_infer::Model;

const BOARDS: &[(&str, &str, &[&str])] = &[
    ("mps2-an386", "thumbv7em-none-eabihf", &["-mcpu=cortex-m4", "-mfloat-abi=hard", "-mfpu=fpv4-sp-d16"]),
    ("lm3s6965evb", "thumbv7m-none-eabi", &["-mcpu=cortex-m3", "-mfloat-abi=soft"]),
    ("microbit", "thumbv6m-none-eabi", &["-mcpu=cortex-m0", "-mfloat-abi=soft"]),
];
const SOURCES: &[&str] = &[
    "Source/FullyConnectedFunctions/arm_fully_connected_per_channel_s8.c",
    "Source/NNSupportFunctions/arm_nn_vec_mat_mult_t_per_ch_s8.c",
    "Source/NNSupportFunctions/arm_nn_vec_mat_mult_t_s16.c",
];

fn fail(msg: &str) -> ! {
    eprintln!("error: {msg}");
    std::process::exit(1);
}

fn i32s(b: &[u8]) -> Vec<i32> {
    b.chunks_exact(4).map(|c| i32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect()
}

fn i8s(b: &[u8]) -> Vec<i8> {
    b.iter().map(|&x| x as i8).collect()
}

fn array<T: std::fmt::Display>(src: &mut String, name: &str, ty: &str, v: &[T]) {
    let items: Vec<String> = v.iter().map(ToString::to_string).collect();
    let _ = writeln!(src, "pub static {name}: [{ty}; {}] = [{}];", v.len(), items.join(", "));
}

fn main() {
    let enabled: Vec<_> = BOARDS
        .iter()
        .filter(|(b, _, _)| {
            env::var_os(format!("CARGO_FEATURE_BOARD_{}", b.to_uppercase().replace('-', "_"))).is_some()
        })
        .collect();
    let &&(board, target, cflags) = match enabled.as_slice() {
        [one] => one,
        _ => fail("enable exactly one of board-mps2-an386, board-lm3s6965evb, board-microbit"),
    };
    if env::var("TARGET").as_deref() != Ok(target) {
        fail(&format!("board-{board} builds for --target {target}"));
    }
    let out = PathBuf::from(env::var_os("OUT_DIR").expect("cargo sets OUT_DIR"));
    let memory = PathBuf::from(format!("../../firmware-example/boards/{board}/memory.x"));
    let text = fs::read_to_string(&memory).unwrap_or_else(|e| fail(&format!("{}: {e}", memory.display())));
    // The peer embeds its blob and has no model partition: its code may use the whole flash,
    // the slots included (the regions stay, unused, so the file's symbols still resolve).
    let whole = match board {
        "mps2-an386" => "4M",
        _ => "256K",
    };
    let text: String = text
        .lines()
        .map(|l| match l.trim_start().strip_prefix("FLASH") {
            Some(_) => format!("  FLASH   : ORIGIN = 0x00000000, LENGTH = {whole}\n"),
            None => format!("{l}\n"),
        })
        .collect();
    fs::write(out.join("memory.x"), text).unwrap_or_else(|e| fail(&format!("writing memory.x: {e}")));
    println!("cargo:rerun-if-changed={}", memory.display());
    cmsis(&out, cflags);
    data(&out);
    println!("cargo:rustc-link-search={}", out.display());
}

/// Compiles the CMSIS-NN sources into `out/libcmsisnn.a`.
fn cmsis(out: &std::path::Path, cflags: &[&str]) {
    let root = env::var("CMSIS_NN")
        .map(PathBuf::from)
        .unwrap_or_else(|_| PathBuf::from("../../../shared/peers/cmsis-nn"));
    let opt = env::var("CMSIS_OPT").unwrap_or_else(|_| "O3".into());
    if !["O3", "Os", "O2"].contains(&opt.as_str()) {
        fail(&format!("CMSIS_OPT={opt}: use O3, O2 or Os"));
    }
    println!("cargo:rerun-if-env-changed=CMSIS_NN");
    println!("cargo:rerun-if-env-changed=CMSIS_OPT");
    let mut objects = Vec::new();
    for src in SOURCES {
        let path = root.join(src);
        println!("cargo:rerun-if-changed={}", path.display());
        let obj = out.join(path.file_stem().expect("a file").to_string_lossy().to_string() + ".o");
        let status = Command::new("arm-none-eabi-gcc")
            .args([
                "-mthumb",
                &format!("-{opt}"),
                "-ffunction-sections",
                "-fdata-sections",
                "-std=c11",
                "-Wall",
            ])
            .args(cflags)
            .arg("-I")
            .arg(root.join("Include"))
            .arg("-c")
            .arg(&path)
            .arg("-o")
            .arg(&obj)
            .status()
            .unwrap_or_else(|e| fail(&format!("arm-none-eabi-gcc (apt install gcc-arm-none-eabi): {e}")));
        if !status.success() {
            fail(&format!("arm-none-eabi-gcc failed on {}", path.display()));
        }
        objects.push(obj);
    }
    let lib = out.join("libcmsisnn.a");
    let _ = fs::remove_file(&lib);
    let status = Command::new("arm-none-eabi-ar").arg("rcs").arg(&lib).args(&objects).status();
    if !status.is_ok_and(|s| s.success()) {
        fail("arm-none-eabi-ar failed");
    }
    println!("cargo:rustc-link-lib=static=cmsisnn");
    let _ = fs::write(out.join("cmsis_opt.txt"), &opt);
}

/// Writes `peer_data.rs`, `model.sfb` and `probe.sfb`.
fn data(out: &std::path::Path) {
    let blob_path = env::var("SF_BLOB").unwrap_or_else(|_| "../../models/reacher.sfb".into());
    let golden_path = env::var("SF_GOLDEN").unwrap_or_else(|_| "../../models/reacher.golden.json".into());
    for (var, p) in [("SF_BLOB", &blob_path), ("SF_GOLDEN", &golden_path)] {
        println!("cargo:rerun-if-env-changed={var}");
        println!("cargo:rerun-if-changed={p}");
    }
    let blob = fs::read(&blob_path).unwrap_or_else(|e| fail(&format!("{blob_path}: {e}")));
    let Ok(Model::Mlp(mlp)) = Model::from_bytes(&blob) else {
        fail(&format!("{blob_path} is not a valid MLP blob"))
    };
    let arrays =
        sf_infer::peer_access::mlp_arrays(&blob).unwrap_or_else(|e| fail(&format!("{blob_path}: {e}")));
    let widths: Vec<usize> = mlp.hidden_widths().collect();
    if mlp.layout() != TrunkLayout::Shared || widths.len() != 2 {
        fail("the peer supports a shared trunk of two hidden layers");
    }
    let (n, h1, h2) = (mlp.inputs(), widths[0], widths[1]);
    let rows = mlp.policies() * mlp.actions() * mlp.features();
    let (tw, tb, tm, ts) = (
        i8s(arrays.trunk.weights),
        i32s(arrays.trunk.bias),
        i32s(arrays.trunk.multiplier),
        i8s(arrays.trunk.shift),
    );
    let zp_in = i8s(arrays.input_zero_point);
    let zp = i8s(arrays.hidden_zero_point);
    let (w1, w2) = tw.split_at(h1 * n);
    // b' = b − Σ_i W_ri·zp_i: CMSIS-NN adds one input offset per tensor.
    let b1: Vec<i32> = (0..h1)
        .map(|r| tb[r] - (0..n).map(|i| i32::from(w1[r * n + i]) * i32::from(zp_in[i])).sum::<i32>())
        .collect();
    let mut src = String::from("// Generated by build.rs from the blob: the CMSIS-NN peer's arrays.\n");
    let consts = [("INPUTS", n), ("H1", h1), ("H2", h2), ("HEAD_ROWS", rows)];
    for (name, v) in consts {
        let _ = writeln!(src, "pub const {name}: usize = {v};");
    }
    let _ = writeln!(
        src,
        "pub const ACTIONS: usize = {};\npub const FEATURES: usize = {};",
        mlp.actions(),
        mlp.features()
    );
    let _ = writeln!(src, "pub const ZP1: i8 = {};\npub const ZP2: i8 = {};", zp[0], zp[1]);
    let _ = writeln!(src, "pub const SCRATCH_W: usize = {};", mlp.scratch_width());
    let quant: Vec<_> = (0..n).map(|i| mlp.input_quant(i).unwrap_or_else(|| fail("input quant"))).collect();
    array(&mut src, "INQ_M", "i32", &quant.iter().map(|q| q.multiplier).collect::<Vec<_>>());
    array(&mut src, "INQ_S", "i8", &quant.iter().map(|q| q.shift).collect::<Vec<_>>());
    array(&mut src, "INQ_ZP", "i8", &quant.iter().map(|q| q.zero_point).collect::<Vec<_>>());
    let shifts = |s: &[i8]| s.iter().map(|&x| i32::from(x)).collect::<Vec<_>>();
    array(&mut src, "L1_W", "i8", w1);
    array(&mut src, "L1_B", "i32", &b1);
    array(&mut src, "L1_M", "i32", &tm[..h1]);
    array(&mut src, "L1_S", "i32", &shifts(&ts[..h1]));
    array(&mut src, "L2_W", "i8", w2);
    array(&mut src, "L2_B", "i32", &tb[h1..]);
    array(&mut src, "L2_M", "i32", &tm[h1..]);
    array(&mut src, "L2_S", "i32", &shifts(&ts[h1..]));
    array(&mut src, "HEAD_W", "i8", &i8s(arrays.head.weights));
    array(&mut src, "HEAD_B", "i32", &i32s(arrays.head.bias));
    array(&mut src, "HEAD_M", "i32", &i32s(arrays.head.multiplier));
    array(&mut src, "HEAD_S", "i32", &shifts(&i8s(arrays.head.shift)));

    let golden: serde_json::Value = serde_json::from_slice(
        &fs::read(&golden_path).unwrap_or_else(|e| fail(&format!("{golden_path}: {e}"))),
    )
    .unwrap_or_else(|e| fail(&format!("{golden_path}: {e}")));
    let rows_of = |key: &str, len: usize| -> Vec<String> {
        let v = golden[key].as_array().unwrap_or_else(|| fail(&format!("{golden_path}: no {key}")));
        v.iter()
            .map(|r| {
                let r: Vec<String> = r
                    .as_array()
                    .into_iter()
                    .flatten()
                    .map(|x| x.as_i64().unwrap_or(i64::MAX).to_string())
                    .collect();
                if r.len() != len {
                    fail(&format!("{golden_path}: {key} row of {} values, want {len}", r.len()));
                }
                format!("[{}]", r.join(", "))
            })
            .collect()
    };
    let obs = rows_of("observations", n);
    let tasks = rows_of("tasks", mlp.features());
    let _ = writeln!(src, "pub static OBS: [[i16; {n}]; {}] = [{}];", obs.len(), obs.join(", "));
    let _ = writeln!(
        src,
        "pub static TASKS: [[i16; {}]; {}] = [{}];",
        mlp.features(),
        tasks.len(),
        tasks.join(", ")
    );
    let (v, r) = mlp.folded_len();
    let _ = writeln!(src, "pub const FOLD_V: usize = {v};\npub const FOLD_R: usize = {r};");
    fs::write(out.join("model.sfb"), &blob).unwrap_or_else(|e| fail(&format!("model.sfb: {e}")));

    // The probe: the same trunk under one identity head (ψ_r = x_r − zp2, exactly: M = 1).
    let dense = |w: &[i8], b: &[i32], m: &[i32], s: &[i8]| DenseSpec {
        weights: w.iter().map(|&x| i16::from(x)).collect(),
        bias: b.to_vec(),
        multiplier: m.to_vec(),
        shift: s.to_vec(),
    };
    let trunk = vec![
        HiddenSpec { dense: dense(w1, &tb[..h1], &tm[..h1], &ts[..h1]), output_zero_point: zp[0] },
        HiddenSpec { dense: dense(w2, &tb[h1..], &tm[h1..], &ts[h1..]), output_zero_point: zp[1] },
    ];
    let identity: Vec<i16> = (0..h2 * h2).map(|i| i16::from(i / h2 == i % h2)).collect();
    let probe_features = 16;
    if h2 % probe_features != 0 {
        fail("the probe needs a last hidden width that is a multiple of 16");
    }
    let probe = MlpSpec {
        policies: 1,
        actions: h2 / probe_features,
        features: probe_features,
        layout: TrunkLayout::Shared,
        obs_frac_bits: mlp.obs_frac_bits(),
        psi_frac_bits: mlp.psi_frac_bits(),
        w_frac_bits: mlp.w_frac_bits(),
        input_quant: quant,
        trunks: vec![trunk],
        heads: vec![DenseSpec {
            weights: identity,
            bias: vec![0; h2],
            multiplier: vec![1 << 30; h2],
            shift: vec![1; h2],
        }],
        head_bits: HeadBits::Eight,
    };
    let probe_blob = write_mlp(&probe).unwrap_or_else(|e| fail(&format!("probe blob: {e}")));
    fs::write(out.join("probe.sfb"), probe_blob).unwrap_or_else(|e| fail(&format!("probe.sfb: {e}")));

    // `scaled.sfb`: the model itself with every head shift lowered by PSI_DROP, so ψ/2^PSI_DROP
    // fits int8; sf-infer's ψ on it is what CMSIS-NN's int8 heads must give at those shifts.
    let (hw, hb, hm, hs) = (
        i8s(arrays.head.weights),
        i32s(arrays.head.bias),
        i32s(arrays.head.multiplier),
        i8s(arrays.head.shift),
    );
    let drop = 8i8.min(hs.iter().map(|&x| x - sf_infer::fixed::SHIFT_MIN).min().unwrap_or(0));
    let scaled_shift: Vec<i8> = hs.iter().map(|&x| x - drop).collect();
    let _ = writeln!(src, "pub const PSI_DROP: i32 = {drop};");
    array(&mut src, "HEAD_S_SCALED", "i32", &shifts(&scaled_shift));
    let per = mlp.actions() * mlp.features();
    let cols = h2;
    let heads = (0..mlp.policies())
        .map(|j| {
            let rows = j * per..(j + 1) * per;
            dense(
                &hw[rows.start * cols..rows.end * cols],
                &hb[rows.clone()],
                &hm[rows.clone()],
                &scaled_shift[rows],
            )
        })
        .collect();
    let scaled = MlpSpec {
        policies: mlp.policies(),
        actions: mlp.actions(),
        features: mlp.features(),
        heads,
        ..probe
    };
    let scaled = write_mlp(&scaled).unwrap_or_else(|e| fail(&format!("scaled blob: {e}")));
    fs::write(out.join("scaled.sfb"), scaled).unwrap_or_else(|e| fail(&format!("scaled.sfb: {e}")));
    fs::write(out.join("peer_data.rs"), src).unwrap_or_else(|e| fail(&format!("peer_data.rs: {e}")));
}
