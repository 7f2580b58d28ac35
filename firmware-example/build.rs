//! Picks the board from the one enabled `board-*` cargo feature and puts its `memory.x` where
//! cortex-m-rt's `link.x` looks for it. It also refuses a target the board's core can't run.
//!
//! By default the firmware holds no model: it reads one from the model partition at boot
//! (`docs/PARTITION.md`), and `model_dims.rs` gets the board's buffer sizes
//! (`PARTITION_BUFFERS`, in `boards/buffers.rs`): the folded-task and scratch sizes of the
//! largest model it accepts.
//!
//! With `SF_BLOB` set (the old way, kept as an option) it copies that blob into `OUT_DIR` to
//! embed, and `model_dims.rs` gets the sizes that blob needs, computed by `sf-infer` itself. A
//! blob that does not validate still builds (with minimal buffers): the firmware reports it at
//! boot. The `f32-baseline` feature always embeds a blob (`SF_BLOB`, default
//! `../models/reacher.sfb`), since its f32 network must be that blob's.
//!
//! With the `f32-baseline` feature it also reads the f32 checkpoint the blob was quantized
//! from (`SF_F32_CKPT`, default `../models/reacher-ckpt/online.safetensors`), checks that it is
//! the blob's network, and writes `f32_net.rs`: its weights as `static` f32 arrays (flash) for
//! `src/baseline.rs`.
use std::{
    env,
    fmt::Write as _,
    fs,
    path::{Path, PathBuf},
    process,
};

/// (board directory, cargo feature, targets whose code that board's core executes).
const BOARDS: &[(&str, &str, &[&str])] = &[
    (
        "mps2-an386",
        "board-mps2-an386",
        &["thumbv7em-none-eabihf", "thumbv7em-none-eabi", "thumbv7m-none-eabi", "thumbv6m-none-eabi"],
    ),
    ("lm3s6965evb", "board-lm3s6965evb", &["thumbv7m-none-eabi", "thumbv6m-none-eabi"]),
    ("microbit", "board-microbit", &["thumbv6m-none-eabi"]),
];

fn fail(msg: &str) -> ! {
    eprintln!("error: {msg}");
    process::exit(1);
}

fn main() {
    let enabled: Vec<_> = BOARDS
        .iter()
        .filter(|(_, feature, _)| {
            let var = format!("CARGO_FEATURE_{}", feature.to_uppercase().replace('-', "_"));
            env::var_os(var).is_some()
        })
        .collect();
    let all = BOARDS.iter().map(|b| b.1).collect::<Vec<_>>().join(", ");
    let &(board, feature, targets) = match enabled.as_slice() {
        [one] => *one,
        [] => fail(&format!("no board selected: enable exactly one of {all}")),
        many => {
            let names = many.iter().map(|b| b.1).collect::<Vec<_>>().join(", ");
            fail(&format!(
                "{} boards selected ({names}): enable exactly one \
                 (--no-default-features drops the default, board-mps2-an386)",
                many.len()
            ))
        }
    };
    let target = env::var("TARGET").unwrap_or_default();
    if !targets.contains(&target.as_str()) {
        fail(&format!(
            "{feature} builds for {} only, not {target}: pass --target {}",
            targets.join(" / "),
            targets[0]
        ));
    }
    if let Ok(old) = env::var("SF_BOARD") {
        if old != board {
            fail(&format!(
                "SF_BOARD={old} is no longer read: the board is the cargo feature (now {feature})"
            ));
        }
    }

    let src = PathBuf::from("boards").join(board).join("memory.x");
    let out = PathBuf::from(env::var_os("OUT_DIR").expect("cargo sets OUT_DIR"));
    if let Err(e) = fs::copy(&src, out.join("memory.x")) {
        fail(&format!("board {board}: {}: {e}", src.display()));
    }
    let baseline = env::var_os("CARGO_FEATURE_F32_BASELINE").is_some();
    println!("cargo:rerun-if-env-changed=SF_BLOB");
    let embedded = baseline || env::var_os("SF_BLOB").is_some();
    let blob = if embedded { embed_blob(&out) } else { partition_dims(&out, board) };
    if embedded {
        println!("cargo:rustc-cfg=sf_embedded_blob");
    }
    println!("cargo:rustc-check-cfg=cfg(sf_embedded_blob)");
    // Updates over the link (`sf_update`): a partition build on a board whose slots the
    // firmware can program (src/board/flash.rs). Always on the MPS2; on the micro:bit only with
    // the `update` feature, which its 27 KiB flash budget leaves out of the default build.
    let update = env::var_os("CARGO_FEATURE_UPDATE").is_some();
    if !embedded && (board == "mps2-an386" || (board == "microbit" && update)) {
        println!("cargo:rustc-cfg=sf_update");
    } else if update {
        println!("cargo:warning=feature `update` has no effect on {board} (no programmable slots) or with an embedded blob");
    }
    println!("cargo:rustc-check-cfg=cfg(sf_update)");
    // Feature `signed` (a default): a build that takes updates over the link takes signed ones
    // only. Such a build must say so, or say `unsigned` (the QEMU demos and tests): a device
    // that takes any model over its link is never built by omission. The others (no
    // programmable slots) are written by a flasher, which can replace the firmware as well, and
    // check no signature.
    let takes_updates = !embedded && (board == "mps2-an386" || (board == "microbit" && update));
    let want_signed = env::var_os("CARGO_FEATURE_SIGNED").is_some();
    let want_unsigned = env::var_os("CARGO_FEATURE_UNSIGNED").is_some();
    if takes_updates {
        match (want_signed, want_unsigned) {
            (true, true) => fail(
                "features `signed` and `unsigned` are both on: choose one (`signed` is a default \
                 feature; --no-default-features drops it)",
            ),
            (false, false) => fail(&format!(
                "this {board} build takes models over its link: choose feature `signed` (only models \
                 signed by a key of SF_SIGNING_KEYS serve; the default build has it) or `unsigned` \
                 (any valid blob serves: the QEMU demos and tests)"
            )),
            _ => {}
        }
    } else if want_signed {
        println!("cargo:warning=feature `signed` has no effect on {board} without updates over the link");
    }
    let signed = takes_updates && want_signed;
    keyring(&out, signed);
    if baseline {
        if target != "thumbv7em-none-eabihf" {
            println!("cargo:warning=f32-baseline on {target}: the f32 arithmetic is done in software");
        }
        f32_net(&out, &blob);
    }
    println!("cargo:rustc-link-search={}", out.display());
    println!("cargo:rerun-if-changed=boards");
    println!("cargo:rerun-if-env-changed=SF_BOARD");
}

/// The most keys a keyring holds: room for the owner's key and its successor during a rotation,
/// and a bound on the boot-time cost of looking a key up.
const MAX_KEYS: usize = 4;

/// Writes `keyring.rs`: `KEYS`, the public keys a slot must be signed by (`None`: an unsigned
/// build), read from the files listed in `SF_SIGNING_KEYS` (comma-separated, relative to
/// firmware-example/; default `../keys/TEST-ONLY-owner.pub`, the test key), and `KEYRING_MARK`,
/// the same keys behind the tag `SFKEYRING` and their count, which `sf-train inspect` finds in
/// the ELF to say which kind a firmware is.
fn keyring(out: &Path, signed: bool) {
    println!("cargo:rerun-if-env-changed=SF_SIGNING_KEYS");
    let list = env::var("SF_SIGNING_KEYS").unwrap_or_else(|_| "../keys/TEST-ONLY-owner.pub".into());
    let mut keys = Vec::new();
    if signed {
        for file in list.split(',').map(str::trim).filter(|f| !f.is_empty()) {
            println!("cargo:rerun-if-changed={file}");
            let text = fs::read_to_string(file).unwrap_or_else(|e| {
                fail(&format!("SF_SIGNING_KEYS: {file}: {e} (make a key with `sf-train key new`)"))
            });
            let t = text.trim();
            let key: Option<Vec<u8>> = (t.len() == 64)
                .then(|| (0..32).map(|i| u8::from_str_radix(&t[2 * i..2 * i + 2], 16).ok()).collect())
                .flatten();
            match key {
                Some(k) => keys.push(k),
                None => fail(&format!(
                    "SF_SIGNING_KEYS: {file}: not a public key file (one line of 64 hex digits)"
                )),
            }
        }
        if keys.is_empty() || keys.len() > MAX_KEYS {
            fail(&format!("SF_SIGNING_KEYS={list}: give 1 to {MAX_KEYS} public key files, comma-separated"));
        }
        if list.contains("TEST-ONLY") {
            println!(
                "cargo:warning=signed with the TEST-ONLY key ({list}), whose secret is public: set \
                 SF_SIGNING_KEYS to your own key's .pub for a real device (keys/README.md)"
            );
        }
        println!("cargo:rustc-cfg=sf_signed");
    }
    println!("cargo:rustc-check-cfg=cfg(sf_signed)");
    let arrays: Vec<String> = keys.iter().map(|k| format!("{k:?}")).collect();
    let mut mark = b"SFKEYRING".to_vec();
    mark.push(keys.len() as u8);
    mark.extend(keys.iter().flatten());
    let mut src = String::new();
    let kind = if signed { format!("Some(&[{}])", arrays.join(", ")) } else { "None".into() };
    let _ = writeln!(src, "/// The keys a slot must be signed by; `None`: this build takes unsigned slots.");
    let _ = writeln!(src, "pub const KEYS: Option<&[[u8; 32]]> = {kind};");
    let _ = writeln!(
        src,
        "/// `SFKEYRING`, the key count and the keys, for `sf-train inspect` to read in the ELF."
    );
    let _ = writeln!(src, "#[used]\npub static KEYRING_MARK: [u8; {}] = {mark:?};", mark.len());
    if let Err(e) = fs::write(out.join("keyring.rs"), src) {
        fail(&format!("writing keyring.rs: {e}"));
    }
}

// PARTITION_BUFFERS: the buffers of the partition build per board.
include!("boards/buffers.rs");

/// Writes `model_dims.rs` for the partition build of `board`; returns no blob.
fn partition_dims(out: &Path, board: &str) -> Vec<u8> {
    let Some(&(_, (v, r, w))) = PARTITION_BUFFERS.iter().find(|(b, _)| *b == board) else {
        fail(&format!("board {board} has no partition buffers in build.rs"));
    };
    write_dims(out, v, r, w);
    Vec::new()
}

fn write_dims(out: &Path, v: usize, r: usize, w: usize) {
    let dims = format!(
        "/// Folded int16 weights the model may need.\npub const FOLD_V: usize = {v};\n\
         /// Folded rows the model may need.\npub const FOLD_R: usize = {r};\n\
         /// Scratch width the model may need.\npub const SCRATCH_W: usize = {w};\n"
    );
    if let Err(e) = fs::write(out.join("model_dims.rs"), dims) {
        fail(&format!("writing model_dims.rs: {e}"));
    }
}

/// Copies the blob into `out` and writes `model_dims.rs`; returns the blob.
fn embed_blob(out: &Path) -> Vec<u8> {
    let path =
        env::var("SF_BLOB").map(PathBuf::from).unwrap_or_else(|_| PathBuf::from("../models/reacher.sfb"));
    println!("cargo:rerun-if-changed={}", path.display());
    let bytes = fs::read(&path).unwrap_or_else(|e| fail(&format!("SF_BLOB {}: {e}", path.display())));
    if let Err(e) = fs::write(out.join("model.sfb"), &bytes) {
        fail(&format!("writing the embedded blob: {e}"));
    }
    let (v, r, w) = match sf_infer::Model::from_bytes(&bytes) {
        Ok(m) => {
            let (v, r) = m.folded_len();
            (v, r, m.scratch_width())
        }
        Err(e) => {
            println!(
                "cargo:warning={} does not validate ({e}); the firmware will report it at boot",
                path.display()
            );
            (0, 0, 0)
        }
    };
    write_dims(out, v, r, w);
    bytes
}

/// One f32 tensor of a safetensors file.
struct Tensor {
    shape: Vec<usize>,
    data: Vec<f32>,
}

/// Reads the f32 checkpoint, checks it against `blob` and writes `f32_net.rs` into `out`.
fn f32_net(out: &Path, blob: &[u8]) {
    let path = env::var("SF_F32_CKPT")
        .map(PathBuf::from)
        .unwrap_or_else(|_| PathBuf::from("../models/reacher-ckpt/online.safetensors"));
    println!("cargo:rerun-if-env-changed=SF_F32_CKPT");
    println!("cargo:rerun-if-changed={}", path.display());
    let ckpt = |msg: String| -> ! { fail(&format!("SF_F32_CKPT {}: {msg}", path.display())) };
    let bytes = fs::read(&path).unwrap_or_else(|e| ckpt(e.to_string()));
    let get = |name: &str| -> Option<Tensor> { safetensor(&bytes, name).unwrap_or_else(|e| ckpt(e)) };
    let mlp = match sf_infer::Model::from_bytes(blob) {
        Ok(sf_infer::Model::Mlp(m)) => m,
        Ok(_) => fail("f32-baseline needs an MLP blob"),
        Err(e) => fail(&format!("f32-baseline needs a valid blob ({e})")),
    };
    if mlp.layout() != sf_infer::mlp::TrunkLayout::Shared || get("trunk1.0.weight").is_some() {
        fail("f32-baseline supports a shared trunk only");
    }
    let widths: Vec<usize> = mlp.hidden_widths().collect();
    let rows = mlp.actions() * mlp.features();
    let mut src = String::new();
    let mut trunk = Vec::new();
    let mut heads = Vec::new();
    // (name, inputs, outputs) of every layer, in order: trunk0.0, trunk0.1, ..., head0, head1, ...
    let mut layers = Vec::new();
    let mut cols = mlp.inputs();
    for (l, &w) in widths.iter().enumerate() {
        layers.push((format!("trunk0.{l}"), cols, w));
        cols = w;
    }
    if get(&format!("trunk0.{}.weight", widths.len())).is_some() {
        ckpt(format!("has more hidden layers than the blob's {}", widths.len()));
    }
    for j in 0..mlp.policies() {
        layers.push((format!("head{j}"), cols, rows));
    }
    if get(&format!("head{}.weight", mlp.policies())).is_some() {
        ckpt(format!("has more heads than the blob's {} policies", mlp.policies()));
    }
    for (name, inputs, outputs) in &layers {
        let tensor = |part: &str, shape: &[usize]| -> Tensor {
            let t =
                get(&format!("{name}.{part}")).unwrap_or_else(|| ckpt(format!("no tensor {name}.{part}")));
            if t.shape != shape {
                ckpt(format!("{name}.{part} has shape {:?}, the blob needs {shape:?}", t.shape));
            }
            t
        };
        let w = tensor("weight", &[*outputs, *inputs]);
        let b = tensor("bias", &[*outputs]);
        let ident = name.to_uppercase().replace('.', "_");
        for (suffix, t) in [("W", &w), ("B", &b)] {
            if let Some(x) = t.data.iter().find(|x| !x.is_finite()) {
                ckpt(format!("{name} holds {x}"));
            }
            let values: Vec<String> = t.data.iter().map(|x| format!("{x:?}")).collect();
            let _ =
                writeln!(src, "static {ident}_{suffix}: [f32; {}] = [{}];", t.data.len(), values.join(", "));
        }
        let layer = format!("Layer {{ w: &{ident}_W, b: &{ident}_B, inputs: {inputs} }}");
        if name.starts_with("trunk") {
            trunk.push(layer);
        } else {
            heads.push(layer);
        }
    }
    let width = widths.iter().copied().fold(mlp.inputs(), usize::max);
    let head = format!(
        "// Generated by build.rs from {}: the f32 network of the blob, for src/baseline.rs.\n\
         /// Observation length.\npub const INPUTS: usize = {};\n\
         /// Actions A.\npub const ACTIONS: usize = {};\n\
         /// Features d.\npub const FEATURES: usize = {};\n\
         /// The widest activation vector (inputs or a hidden layer).\npub const WIDTH: usize = {width};\n\
         /// The shared trunk, input side first (ReLU after each layer).\n\
         pub static TRUNK: [Layer; {}] = [{}];\n\
         /// One head per policy: `A·d` rows, ψ of action a and feature k in row `a·d + k`.\n\
         pub static HEADS: [Layer; {}] = [{}];\n",
        path.display(),
        mlp.inputs(),
        mlp.actions(),
        mlp.features(),
        trunk.len(),
        trunk.join(", "),
        heads.len(),
        heads.join(", "),
    );
    if let Err(e) = fs::write(out.join("f32_net.rs"), head + &src) {
        fail(&format!("writing f32_net.rs: {e}"));
    }
}

/// Tensor `name` of a safetensors file (`u64` LE header length, JSON header, little-endian
/// data), which must be F32; `None` if the file has no such tensor.
fn safetensor(file: &[u8], name: &str) -> Result<Option<Tensor>, String> {
    let len = file.get(..8).map(|b| u64::from_le_bytes(b.try_into().unwrap_or_default()));
    let start = len.and_then(|n| usize::try_from(n).ok()).and_then(|n| n.checked_add(8));
    let header = start.and_then(|end| file.get(8..end)).ok_or("truncated header")?;
    let data = file.get(start.unwrap_or(0)..).unwrap_or_default();
    let header = std::str::from_utf8(header).map_err(|_| "header is not UTF-8")?;
    let mut parser = Json { s: header.as_bytes(), i: 0 };
    let json = parser.value()?;
    let Some(entry) = json.get(name) else { return Ok(None) };
    if entry.get("dtype").and_then(JsonValue::str) != Some("F32") {
        return Err(format!("{name} is not F32"));
    }
    let numbers = |key: &str| -> Result<Vec<usize>, String> {
        match entry.get(key) {
            Some(JsonValue::Arr(v)) => v
                .iter()
                .map(|x| match x {
                    JsonValue::Num(n) if *n >= 0.0 && n.fract() == 0.0 => Ok(*n as usize),
                    _ => Err(format!("{name}.{key} is not a list of sizes")),
                })
                .collect(),
            _ => Err(format!("{name} has no {key}")),
        }
    };
    let shape = numbers("shape")?;
    let &[a, b] = numbers("data_offsets")?.as_slice() else {
        return Err(format!("{name}.data_offsets is not [begin, end]"));
    };
    let raw = data.get(a..b).filter(|_| a <= b).ok_or(format!("{name} lies outside the file"))?;
    if raw.len() != 4 * shape.iter().product::<usize>() {
        return Err(format!("{name}: {} bytes for shape {shape:?}", raw.len()));
    }
    let data = raw.chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect();
    Ok(Some(Tensor { shape, data }))
}

/// A JSON value, as much as a safetensors header needs.
enum JsonValue {
    Obj(Vec<(String, JsonValue)>),
    Arr(Vec<JsonValue>),
    Str(String),
    Num(f64),
    /// `true`, `false` or `null`.
    Lit,
}

impl JsonValue {
    fn get(&self, key: &str) -> Option<&JsonValue> {
        match self {
            JsonValue::Obj(v) => v.iter().find(|(k, _)| k == key).map(|(_, x)| x),
            _ => None,
        }
    }

    fn str(&self) -> Option<&str> {
        match self {
            JsonValue::Str(s) => Some(s),
            _ => None,
        }
    }
}

/// A strict recursive-descent JSON parser over `s` from position `i`.
struct Json<'a> {
    s: &'a [u8],
    i: usize,
}

impl Json<'_> {
    fn ws(&mut self) {
        while self.s.get(self.i).is_some_and(u8::is_ascii_whitespace) {
            self.i += 1;
        }
    }

    fn eat(&mut self, c: u8) -> bool {
        self.ws();
        let hit = self.s.get(self.i) == Some(&c);
        self.i += usize::from(hit);
        hit
    }

    fn err<T>(&self, what: &str) -> Result<T, String> {
        Err(format!("header JSON: {what} at byte {}", self.i))
    }

    fn value(&mut self) -> Result<JsonValue, String> {
        self.ws();
        match self.s.get(self.i) {
            Some(b'{') => {
                self.i += 1;
                let mut v = Vec::new();
                if self.eat(b'}') {
                    return Ok(JsonValue::Obj(v));
                }
                loop {
                    self.ws();
                    let key = self.string()?;
                    if !self.eat(b':') {
                        return self.err("expected ':'");
                    }
                    v.push((key, self.value()?));
                    if self.eat(b'}') {
                        return Ok(JsonValue::Obj(v));
                    }
                    if !self.eat(b',') {
                        return self.err("expected ',' or '}'");
                    }
                }
            }
            Some(b'[') => {
                self.i += 1;
                let mut v = Vec::new();
                if self.eat(b']') {
                    return Ok(JsonValue::Arr(v));
                }
                loop {
                    v.push(self.value()?);
                    if self.eat(b']') {
                        return Ok(JsonValue::Arr(v));
                    }
                    if !self.eat(b',') {
                        return self.err("expected ',' or ']'");
                    }
                }
            }
            Some(b'"') => self.string().map(JsonValue::Str),
            Some(b't' | b'f' | b'n') => {
                for lit in ["true", "false", "null"] {
                    if self.s[self.i..].starts_with(lit.as_bytes()) {
                        self.i += lit.len();
                        return Ok(JsonValue::Lit);
                    }
                }
                self.err("unknown literal")
            }
            _ => {
                let start = self.i;
                while self.s.get(self.i).is_some_and(|c| b"+-.eE0123456789".contains(c)) {
                    self.i += 1;
                }
                let text = std::str::from_utf8(&self.s[start..self.i]).unwrap_or_default();
                match text.parse() {
                    Ok(n) => Ok(JsonValue::Num(n)),
                    Err(_) => self.err("expected a value"),
                }
            }
        }
    }

    fn string(&mut self) -> Result<String, String> {
        if self.s.get(self.i) != Some(&b'"') {
            return self.err("expected a string");
        }
        self.i += 1;
        let mut out = Vec::new();
        loop {
            match self.s.get(self.i).copied() {
                None => return self.err("unterminated string"),
                Some(b'"') => break,
                Some(b'\\') => {
                    let esc = self.s.get(self.i + 1).copied();
                    self.i += 2;
                    let c = match esc {
                        Some(b'u') => {
                            let hex =
                                self.s.get(self.i..self.i + 4).and_then(|h| std::str::from_utf8(h).ok());
                            let code = hex.and_then(|h| u32::from_str_radix(h, 16).ok());
                            self.i += 4;
                            match code.and_then(char::from_u32) {
                                Some(c) => c,
                                None => return self.err("bad \\u escape"),
                            }
                        }
                        Some(b'n') => '\n',
                        Some(b't') => '\t',
                        Some(b'r') => '\r',
                        Some(b'b') => '\u{8}',
                        Some(b'f') => '\u{c}',
                        Some(c @ (b'"' | b'\\' | b'/')) => char::from(c),
                        _ => return self.err("bad escape"),
                    };
                    out.extend_from_slice(c.encode_utf8(&mut [0; 4]).as_bytes());
                    continue;
                }
                Some(c) => out.push(c),
            }
            self.i += 1;
        }
        self.i += 1;
        String::from_utf8(out).or_else(|_| self.err("string is not UTF-8"))
    }
}
